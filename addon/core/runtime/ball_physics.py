"""Ball stage: the network's ball, shots, drops, catches, bounces and steals, for a character's
own ball and for one ball shared by all characters, through one path.

A ball obeys physics unless a hand is on it. A ball under a character's control follows its holder's
network ball (w * position / w) only as far as a palm predicting hand contact is within
`hand_reach_m` of its surface (`hand_grip`: the arm reaches for it) and the palm is at it (within
`hand_hold_m` + the arm's reach `hand_ik_max_m`, `_touching`); otherwise it flies like a free ball:
gravity, floor bounces with `restitution`, no turn in mid-air (a falling ball turns back up only at
a palm shown at it; a palm on top of it only pushes it, `lifts`). A dribbling push (the hand letting
go of a ball moving down) is given the downward speed whose bounce brings the ball back up to the hand
that pushed it (`dribble_release_speed`), aimed where the hand will be and clear of the legs, as a
player's push does (an armed shot stays armed through it). A shot releases it from the hands into a
ballistic flight
(`shot_velocity`), at the top of the lift or when the hands let go there; when the network
lets go it drops with its last velocity; a free ball bounces and rolls, and is caught by a character
predicting hand contact near it. Never below the floor (z >= radius), never inside a torso (a
capsule from the hips to the neck) and never inside a leg (capsules along the thighs and shins,
`push_out_of_legs`): pushed out, a loose ball's velocity into the body reflected (a controlled ball
slides past its character's own legs, its flight kept). With a shared ball the others
defend: a stealing palm within the catch radius takes it, and it goes from that palm to the
stealer's network ball over `handover_s`.
"""
from __future__ import annotations

import math

import numpy as np

from ..ballsolve import GRAVITY

# The live shot: with no rim in the scene, a shoot press launches towards a free throw's rim
# (4.6 m ahead, 3.05 m up) at a 52 degree arc. The analysis of mocap no longer uses a rim: it takes
# the hands' own release velocity (docs/ball.md).
SHOT_TARGET = (4.6, 3.05)
SHOT_ANGLE_DEG = 52.0
from ..contacts import CONTACT_BONES
from ..features import BALL_CONTROL_RADIUS, FRAME_S
from .encode import BALL_OUTPUT, CONTROL, NOW, PAST, unweigh
from .pose import palms as palm_centres
from .state import NEVER_S, SharedBall
from .steal import PRESSED
from .vectors import clip, length, smoothstep, to_local, to_world, unit, yaw_vec

HAND_CONTACTS = [CONTACT_BONES.index("left_hand"), CONTACT_BONES.index("right_hand")]
BALL_FLOOR_CONTACT = CONTACT_BONES.index("ball")
SHOT_TAKEN_S = -1e9  # shoot_time after a shot: one shot per press
NOT_ARMED = -1.0  # shot_clock with no shot armed
SHOT_TOP_DROP_M = 0.02  # a held ball this far below its highest since the lift has passed the top
SHOT_LET_GO_M = 0.05  # the hands letting go of an armed shot's ball within this of its highest: the shot
BOUNCE_FRICTION = 0.9  # of the horizontal speed kept at each bounce
ROLL_SPEED = 0.5  # m/s: a bounce slower than this stops bouncing; the ball rolls
ROLLING_RESISTANCE = 0.8  # 1/s: the share of a rolling ball's speed lost per second
FALLBACK_SHOT_SPEED = 7.0  # m/s, when no arc reaches the rim from the release point
STEAL_TAKES = 0.5  # steal weight from which a stealing palm can take the ball
BODY_PASSES = 3  # rounds of pushing the ball out of the legs, the torso and the floor
TRAJ_POSITION, TRAJ_DIRECTION, TRAJ_PIVOT = CONTROL.position, CONTROL.direction, CONTROL.xy("pivot")
PIVOT_KNOWN = 0.3  # a predicted dribble pivot (a unit direction, smoothed) at least this long has a direction
DRIBBLE_MIN_REACH_M = 0.25  # a dribble comes up at least this far out from the root
# A dribbling push aims the ball this far clear of the shins (beyond touching), moving it out to
# the dribbling hand's side in steps until it is.
DRIBBLE_LEG_MARGIN = 0.03
GRIP_REACHED, GRIP_PULLS = 0.4, 0.2  # the grip at which the palm is on the ball / from which it moves it
GRIP_LETTING_GO = 0.05  # a grip falling faster than this a frame lets go (the arm IK stops reaching)
ON_TOP = 0.5  # a palm this far (x radius) above the ball's centre is on top of it (30 degrees up)
TWO_HANDS_GRIP = 0.05  # each hand gripping at least this: the ball is held in both
SHOWN_SLACK_M = 0.02  # a palm shown this much farther than holding distance is still at the ball (a frame's move)
PALM_GAP_M = 0.01  # a held ball's surface this far from the palm centre (the fingers' pads)
DRIBBLE_CLEAR_STEP_M, DRIBBLE_CLEAR_STEPS = 0.03, 12
DRIBBLE_CLEAR_FROM = 3  # frames after the push (the ball is where the hand let it go before that)
LEVEL_MIN = 0.4  # a controlled ball leaves a leg sideways unless its way out is steeper than ~66 degrees


def shot_velocity(start: np.ndarray, facing: np.ndarray, floor: float = 0.0, gravity: float = GRAVITY,
                  distance: float = SHOT_TARGET[0], rim: float = SHOT_TARGET[1], angle_deg: float = SHOT_ANGLE_DEG):
    """Release velocity (3,) of a set shot from `start` to a rim `distance` ahead along `facing`."""
    theta = math.radians(angle_deg)
    rise = rim - (float(start[2]) - floor)
    denom = 2 * math.cos(theta) ** 2 * (distance * math.tan(theta) - rise)
    speed = math.sqrt(gravity * distance ** 2 / denom) if denom > 0 else FALLBACK_SHOT_SPEED
    return np.array([*(np.asarray(facing) * speed * math.cos(theta)), speed * math.sin(theta)])


class _Frame:
    """What every ball of one frame reads: the network's balls, the palms, the hand contacts."""

    def __init__(self, st, rig, s, ball_out, facing):
        known, position, velocity = unweigh(ball_out[:, :BALL_OUTPUT.width], BALL_OUTPUT, s.ball_weight_min)
        self.net = known[:, 0]
        self.net_pos, self.net_vel = to_world(facing, position) + st.root_pos, to_world(facing, velocity)
        self.palms = palm_centres(rig, st.g_rot, st.g_pos)
        self.contact = st.contacts[:, HAND_CONTACTS] > s.contact_threshold
        self.facing = facing
        self.legs = leg_capsules(st, rig, s)
        self.neck_z = None if rig.neck is None else st.g_pos[:, rig.neck, 2]


def step_ball(st, rig, s, ball_out, facing, shoot, shared: SharedBall | None) -> None:
    """One frame of every ball, then the floor, the torsos and the ball histories."""
    pressed = shoot > PRESSED
    fresh = pressed & (st.shoot_time == 0.0)  # a press starts: it arms a shot (`_shot_leaves`)
    st.shoot_time = np.where(pressed, st.shoot_time + FRAME_S, 0.0)
    st.shot_clock = np.where(fresh, 0.0, np.where(st.shot_clock >= 0.0, st.shot_clock + FRAME_S, NOT_ARMED))
    st.shot_clock[st.shot_clock > s.shot_window_s + FRAME_S] = NOT_ARMED  # (a free ball's press runs out)
    st.shot_low = np.where(fresh, NEVER_S, st.shot_low)
    st.shot_high = np.where(fresh, -NEVER_S, st.shot_high)
    st.since_release = st.since_release + FRAME_S
    frame = _Frame(st, rig, s, ball_out, facing)
    st.hand_grip = np.zeros_like(st.hand_grip)  # (set by the hand that holds a ball this frame)
    n = len(st.root_pos)
    # A held ball moves with its holder where `root_follow` moved the root past the network's step,
    # as far as the hands hold it (the network's hands carry it only as fast as its own root).
    if shared is None:
        st.ball_pos[:, :2] += st.follow_step * (st.hand_weight * ~st.ball_free)[:, None]
    elif shared.owner is not None:
        st.ball_pos[0, :2] += st.follow_step[shared.owner] * st.hand_weight[shared.owner]
    if shared is None:  # a ball each
        for i in range(n):
            holder = _one_ball(st, s, frame, i, None if st.ball_free[i] else i, np.array([i]), None)
            st.ball_free[i] = holder is None
    else:
        owner = _one_ball(st, s, frame, 0, shared.owner, np.arange(n), shared)
        shared.owner = _steal(st, s, frame, owner, shared)
        for a in (st.ball_pos, st.ball_vel):
            a[1:] = a[0]
        st.ball_free[:] = shared.owner is None
    st.ball_pos[:, 2] = np.maximum(st.ball_pos[:, 2], s.floor + s.ball_radius)
    # (whose legs a ball slides past: its controlling character's, `push_out_of_legs`)
    controlled = ~st.ball_free if shared is None else np.arange(n) == (-1 if shared.owner is None else shared.owner)
    for _ in range(BODY_PASSES):  # (out of one capsule can be into the next: a few passes)
        push_out_of_legs(st, rig, s, shared is not None, controlled)
        push_out_of_torso(st, rig, s, shared is not None)
        st.ball_pos[:, 2] = np.maximum(st.ball_pos[:, 2], s.floor + s.ball_radius)
    st.ball_hist[:, :PAST] = st.ball_hist[:, 1:]
    st.ball_hist[:, PAST] = st.ball_pos
    st.ball_vel_hist[:, :PAST] = st.ball_vel_hist[:, 1:]
    st.ball_vel_hist[:, PAST] = st.ball_vel


def _one_ball(st, s, frame: _Frame, row: int, holder, catchers: np.ndarray, shared: SharedBall | None):
    """Ball `row` for one frame, held by `holder` (None: free) and catchable by `catchers`; returns
    who holds it after."""
    if holder is not None:
        if _carry(st, s, frame, row, holder, shared):
            return holder
        st.since_release[catchers] = 0.0  # released: shot, or the network let go (it drops as it moved)
        if shared is not None:
            shared.handover_left = 0.0
    ballistic(st, s, row)
    if st.since_release[row] < s.catch_delay_s:
        return None
    near = length(frame.palms[catchers] - st.ball_pos[row])  # (C, 2)
    catching = frame.net[catchers] & np.any((near < s.catch_radius) & frame.contact[catchers], axis=-1)
    if not catching.any():
        return None
    catcher = int(catchers[np.argmin(np.where(catching, near.min(axis=-1), np.inf))])  # the nearest
    # Caught: the catcher's hand takes the ball from where it is, through its grip (`_carry`), so
    # the ball never jumps to the network's.
    st.hand_weight[catcher], st.pushed[catcher] = 0.0, False
    return catcher


def _carry(st, s, frame: _Frame, row: int, holder: int, shared: SharedBall | None) -> bool:
    """A held ball for one frame; False when it leaves the hands (a shot, or the network let go)."""
    pos, vel = st.ball_pos[row], st.ball_vel[row]
    net = frame.net[holder]
    # (the neck's height above the floor: a ball held above it has been lifted, however little since
    # the press)
    neck = np.inf if frame.neck_z is None else float(frame.neck_z[holder]) - s.floor
    armed = st.shot_clock[holder] >= 0.0
    if armed and _in_hands(st, s, frame, holder, pos) and _shot_leaves(st, s, holder, pos[2] - s.floor, vel[2], net, neck):
        _shoot(st, s, frame, holder, pos, vel)
        return False
    if shared is not None and shared.handover_left > 0:  # just stolen: from the stealer's palm to its network's ball
        shared.handover_left = max(shared.handover_left - FRAME_S, 0.0)
        held = frame.palms[holder, st.steal_side[holder]] + shared.handover_offset
        k = smoothstep(1.0 - shared.handover_left / max(s.handover_s, 1e-6)) if net else 0.0
        new = held + ((frame.net_pos[holder] if net else held) - held) * k
        vel[:] = (new - pos) / FRAME_S
        pos[:] = new
        return True
    # Let go: the network has no ball any more, or (with free-ball physics) the ball has got away
    # out of the character's control radius.
    away = s.free_ball_physics and length(pos[:2] - st.root_pos[holder, :2]) > BALL_CONTROL_RADIUS
    if not net or away:
        st.hand_weight[holder], st.hand_grip[holder], st.picking_up[holder] = 0.0, 0.0, False
        return False
    # The hand's grip: a palm predicting contact within reach of the ball's surface. It takes hold
    # over grip_blend_s and lets go at once.
    before = st.hand_weight[holder]
    palms, contact = frame.palms[holder], st.contacts[holder, HAND_CONTACTS]
    # (a hand holds the ball where the network has its own ball in that hand too)
    # An armed press that finds the ball out of the hands and below them picks it up (`shot_reach_m`),
    # until the hands hold it.
    if not armed:
        st.picking_up[holder] = False
    elif before < s.pick_up_below and pos[2] + s.ball_radius < palms[:, 2].min():
        st.picking_up[holder] = True
    picking = bool(st.picking_up[holder])
    reach = s.shot_reach_m if picking else s.hand_reach_m
    grips = np.minimum(hand_grips(s, palms, contact, pos, reach), hand_grips(s, palms, contact, frame.net_pos[holder], reach))
    st.pushed[holder] &= vel[2] <= 0.0
    if st.pushed[holder] and s.free_ball_physics:
        grips[:] = 0.0  # pushed down: the hand meets it again on its way back up, not on its way down
    grip = float(grips.max()) if s.free_ball_physics else 1.0
    hand = int(np.argmax(grips))  # the holding palm
    w = grip if grip <= before else min(grip, before + FRAME_S / max(s.grip_blend_s, 1e-6))
    st.hand_weight[holder] = w
    # The grip first brings the palm onto the ball (the arm's IK, `pose.hands_to_ball`, full from
    # GRIP_REACHED), then the ball into the network's hand (from GRIP_PULLS on): a hand reaching for
    # the ball touches it before it moves it.
    # (letting go, the palm stays with the network's hand: the IK only ever reaches for the ball)
    reaching = s.free_ball_physics and grip >= before - GRIP_LETTING_GO
    if s.free_ball_physics:
        # A palm on top of a ball on its way down that has let go (its grip falling, the palm off the
        # ball's surface) and then takes it back has pushed it (`lifts`): the push below, not a pull
        # back up from above (a mid-air yo-yo).
        falling_under = vel[2] < 0.0 and not lifts(s, palms, grips, pos)
        if falling_under and st.letting_go[holder] and reaching and grip > before:
            st.hand_weight[holder] = w = 0.0
            reaching = False
        st.letting_go[holder] = falling_under and w > 0.0 and (
            st.letting_go[holder] or (not reaching and length(palms[hand] - pos) - s.ball_radius > s.hand_hold_m))
    st.hand_grip[holder] = clip(np.minimum(grips, w) / GRIP_REACHED, 0.0, 1.0) if reaching else 0.0
    w, held = (_pull(w), _pull(before)) if s.free_ball_physics else (1.0, 1.0)
    if w > 0.0 and (held == 0.0 or pos[2] >= st.dribble_top[holder]):  # the top of this touch so far
        st.dribble_top[holder] = pos[2]
        st.dribble_spot[holder] = to_local(frame.facing[holder:holder + 1], (pos[:2] - st.root_pos[holder, :2])[None])[0]
    if held > 0.0 and w == 0.0 and vel[2] < 0.0 and s.dribble_return and st.dribble_top[holder] > pos[2]:
        # The hands let go of a ball on its way down. At the top of an armed shot's lift (risen
        # shot_lift_m, within SHOT_LET_GO_M of its highest), or above the neck (a gather that lifted
        # the ball overhead before the press leaves less than shot_lift_m to rise; nobody dribbles
        # from there), it is the shot; else a dribble push. An armed shot stays armed through it,
        # its lift measured afresh once the ball is back in the hands: a gather that slips out of
        # weak hands is dribbled back up and shot (a shot leaves only from the hands, `_in_hands`,
        # so one thrown at the window's end never goes up from a bouncing ball).
        below = _below_lift_top(st, s, holder, pos[2] - s.floor, neck)
        if armed and ((below is not None and below <= SHOT_LET_GO_M) or pos[2] - s.floor > neck):
            _shoot(st, s, frame, holder, pos, vel)
            return False
        st.shot_low[holder], st.shot_high[holder] = NEVER_S, -NEVER_S
        side = int(np.argmin(length(frame.palms[holder] - pos)))
        dribble_push(st, s, row, holder, side, frame.legs)
        st.pushed[holder] = True
    start = pos.copy()
    flight_z = _flight(pos, vel, s, 1)[1, 2] if vel[2] < 0.0 else None  # (falling: where it falls to)
    if s.free_ball_physics:  # only a palm at the ball moves it (a hand reaching for it does not yet)
        w *= _touching(s, palms, grips, pos, s.shot_ik_max_m if picking else None)
    if picking and st.hand_weight[holder] >= s.pick_up_held:
        st.picking_up[holder] = False
    if not ballistic_held(st, s, row, w):
        return True
    # Held: the ball rides on the holding palms, on the side of them the network has its ball, as
    # far as the grip holds it (without free-ball physics: the network's ball itself).
    goal = frame.net_pos[holder].copy()
    if s.free_ball_physics and grips.sum() > 0:
        side = frame.net_pos[holder] - palms
        on_palm = palms + side / np.maximum(length(side, True), 1e-9) * (s.ball_radius + PALM_GAP_M)
        goal = (grips[:, None] * on_palm).sum(axis=0) / grips.sum()
    # Ball-floor snapping: the predicted ball-floor contact pulls a held ball to the floor; with
    # physics only as far as it stays under a holding palm (further, it left the hand lying on the
    # floor with nothing to bring it back: the hand's push, once the grip lets go, takes it down).
    snap = smoothstep(st.contacts[holder, BALL_FLOOR_CONTACT] / s.ball_contact_threshold)
    low = goal[2] + (s.floor + s.ball_radius - goal[2]) * snap
    if s.free_ball_physics and grips.sum() > 0:
        low = max(low, float(palms[grips > 0, 2].min()) - s.ball_radius - PALM_GAP_M - s.hand_hold_m)
    goal[2] = min(goal[2], low)
    # A falling ball is turned back up only by a palm shown at it (where the arm's IK put it last
    # frame): a hand taking it over from the side, still 15-25 cm off, lets it fall on until it is.
    if s.free_ball_physics and flight_z is not None and goal[2] > flight_z:
        if length(st.palms_shown[holder, hand] - start) - s.ball_radius > s.hand_hold_m + PALM_GAP_M + SHOWN_SLACK_M:
            goal[2] = flight_z
    pos[:] = pos + (goal - pos) * w
    vel[:] = (pos - start) / FRAME_S if s.free_ball_physics else frame.net_vel[holder]
    return True


def _in_hands(st, s, frame: _Frame, holder: int, pos) -> bool:
    """Whether a shot can leave from the hands: a palm within `hand_reach_m` of the ball and the ball
    not pushed down and on its way to the floor. An armed press while the ball bounces loose out of
    their reach, or before a push has come back up, throws nothing: thrown from there it would leap
    up in mid-air."""
    return not s.free_ball_physics or (not st.pushed[holder] and bool(
        palm_nearness(s, frame.palms[holder], pos, s.hand_reach_m).any()))


def _shoot(st, s, frame: _Frame, holder: int, pos, vel) -> None:
    """The held ball leaves as the shot (`shot_velocity`); one shot per press."""
    vel[:] = shot_velocity(pos, frame.facing[holder], s.floor, s.gravity)
    st.shoot_time[holder], st.shot_clock[holder] = SHOT_TAKEN_S, NOT_ARMED
    st.picking_up[holder] = False


def _shot_leaves(st, s, holder: int, height: float, rising: float, net: bool, neck: float = np.inf) -> bool:
    """Whether an armed shot (a shoot press within `shot_window_s`) leaves the hands this frame: at
    the top of the lift (the held ball has risen `shot_lift_m` above its lowest since the press and
    come back down from its highest by SHOT_TOP_DROP_M), when the network lets the ball go, rising
    past `shot_release_height`, or at the end of the window. A shooter releases at the top of the
    arms' extension, not when the button says; the network's own lift comes after the press (the
    shoot label covers the gather). Tracks the lift in `shot_low` / `shot_high` as it goes."""
    clock = st.shot_clock[holder]
    if clock < 0.0:
        return False
    st.shot_low[holder] = min(st.shot_low[holder], height)
    st.shot_high[holder] = max(st.shot_high[holder], height) if height > st.shot_low[holder] else height
    # (past the top: come down a little from the highest point after the lift, so that a slow lift
    # pausing for a frame is no top)
    below = _below_lift_top(st, s, holder, height, neck)
    top = below is not None and below >= SHOT_TOP_DROP_M
    return bool(top or not net or clock >= s.shot_window_s or (height >= s.shot_release_height and rising > 0.0))


def _below_lift_top(st, s, holder: int, height: float, neck: float = np.inf) -> float | None:
    """How far (m) the held ball is below the highest point of an armed shot's lift, once it has
    risen `shot_lift_m` from its lowest since the press or its highest is above the `neck` (heights
    above the floor; as `_shot_leaves` tracks them); else None. A gather that brought the ball up
    to the head before the press leaves less than `shot_lift_m` to rise: held there, it was lifted."""
    high, low = st.shot_high[holder], st.shot_low[holder]
    return float(high - height) if high - low >= s.shot_lift_m or high > neck else None


def _touching(s, palms: np.ndarray, grips: np.ndarray, ball: np.ndarray, ik_max=None) -> float:
    """How much a gripping palm is at the ball, 0..1: full within `hand_hold_m` of its surface, none
    from `hand_hold_m + hand_ik_max_m` on (the farthest the arm's IK brings a palm onto the ball).
    A grip whose palm is farther reaches for the ball but does not move it: a ball moved by a hand
    30 cm away stops and turns in mid-air."""
    near = palm_nearness(s, palms, ball, s.hand_hold_m + (s.hand_ik_max_m if ik_max is None else ik_max))
    return float(np.max(np.where(grips > 0.0, near, 0.0)))


def lifts(s, palms: np.ndarray, grips: np.ndarray, ball: np.ndarray) -> bool:
    """Whether the hands holding the ball can lift it: a palm under it or at its side can, as can two
    palms pressing it between them (each gripping at least TWO_HANDS_GRIP); the holding palm on top of
    it (centre above ON_TOP of the radius over the ball's centre) only presses it down, so when it
    lets go and takes it back on its way down it has pushed the ball (`_carry`). Left to it, such a
    hand pulled the ball back up from 15 cm above it: a mid-air yo-yo. (Holding every ball under a
    palm on top to this was tried: the bounce tops sank below the network's hands and 16 of the 84
    evaluation runs lost the ball against 6, docs/runtime.md "The ball".)"""
    if np.all(grips >= TWO_HANDS_GRIP):
        return True
    return bool(palms[int(np.argmax(grips)), 2] - ball[2] <= ON_TOP * s.ball_radius)


def _pull(grip: float) -> float:
    """How far a grip moves the ball into the hand, 0..1 (nothing below GRIP_PULLS)."""
    return float(smoothstep((grip - GRIP_PULLS) / (1.0 - GRIP_PULLS)))


def ballistic_held(st, s, row: int, w: float) -> bool:
    """A controlled ball's frame before the hand: in free flight (gravity, bounce) when no hand holds
    it (w = 0; returns False), else left for the hand to move (True)."""
    if w > 0.0:
        if w < 1.0:  # partly held: the flight it would take is where the hand starts from
            ballistic(st, s, row)
        return True
    ballistic(st, s, row)
    return False


def hand_grips(s, palms: np.ndarray, contact: np.ndarray, ball: np.ndarray, reach=None) -> np.ndarray:
    """(..., 2) how much each hand holds a ball, 0..1: its palm's (palms (..., 2, 3)) nearness to the
    ball's surface (1 within `hand_hold_m`, 0 from `hand_reach_m` on) times its predicted hand
    contact (contact (..., 2), 0..1; full from `contact_threshold` on)."""
    touching = smoothstep(np.asarray(contact) / max(s.contact_threshold, 1e-6))
    return palm_nearness(s, palms, ball, s.hand_reach_m if reach is None else reach) * touching


def palm_nearness(s, palms: np.ndarray, ball: np.ndarray, far: float) -> np.ndarray:
    """(..., 2) each palm's (palms (..., 2, 3)) nearness to the ball's surface, 0..1: 1 within
    `hand_hold_m`, 0 from `far` on, smooth between."""
    gap = length(palms - np.asarray(ball)[..., None, :]) - s.ball_radius
    return smoothstep((far - gap) / max(far - s.hand_hold_m, 1e-6))


def dribble_push(st, s, row: int, holder: int, side: int, legs=None) -> None:
    """A dribbling push (the hand lets go of ball `row` moving down): as fast as the bounce back up to
    just above the height the hand took it at (`dribble_top` + `dribble_rise_m`) needs, and aimed to come up as far out from
    the body as the hand took it (`dribble_spot`), in the direction the network's dribble pivot has
    the ball then (else where it was taken), the body moved on along the holder's trajectory."""
    pos, vel = st.ball_pos[row], st.ball_vel[row]
    vel[2] = -dribble_release_speed(pos[2], st.dribble_top[holder] + s.dribble_rise_m, s)
    rest, e = s.floor + s.ball_radius, s.restitution
    impact = math.sqrt(vel[2] ** 2 + 2.0 * s.gravity * max(pos[2] - rest, 0.0))
    down = (impact + vel[2]) / s.gravity  # (vel[2] < 0)
    up = e * impact / s.gravity  # to the top of the bounce
    ahead = int(min(round((down + up) / FRAME_S), PAST))
    later = st.traj[holder, NOW + ahead]
    facing = unit(later[TRAJ_DIRECTION])[None]
    spot = later[TRAJ_POSITION] + to_world(facing, st.dribble_spot[holder][None])[0]
    pivot = later[TRAJ_PIVOT]  # where the network has the ball then (a crossover: the other side)
    if length(pivot) > PIVOT_KNOWN:
        spot = later[TRAJ_POSITION] + unit(pivot) * max(length(st.dribble_spot[holder]), DRIBBLE_MIN_REACH_M)
    vel[:2] = (spot - pos[:2]) / max(down + BOUNCE_FRICTION * up, 1e-3)
    if legs is None:
        return
    # Aimed clear of the legs (as they will be, carried along the trajectory) the whole way down and
    # back up, moving the spot out to the side of the body it is on until it is: the pushing hand's
    # side for a dribble, the other hand's for a crossover (moved back to the pushing hand's side, a
    # crossover would come up where the network's other hand does not go for it). Never clear in
    # DRIBBLE_CLEAR_STEPS, the spot that came closest is kept. (Moving it ahead as well was tried:
    # more balls lost, docs/evaluation.md "Session 12".)
    a, b, radii = legs
    moved = st.traj[holder, NOW:NOW + ahead + 1, TRAJ_POSITION] - st.traj[holder, NOW, TRAJ_POSITION]
    lateral = to_local(facing, (spot - later[TRAJ_POSITION])[None])[0, 1]
    toward = (1.0 if side == 0 else -1.0) if abs(lateral) < 1e-9 else float(np.sign(lateral))
    out = to_world(facing, np.array([[0.0, toward]]))[0]
    lift = np.zeros((ahead + 1, 1, 3))  # the legs at each frame of the flight
    lift[:, 0, :2] = moved
    starts, ends = a[holder][None] + lift, b[holder][None] + lift
    best, best_clearance = vel[:2].copy(), -np.inf
    for _ in range(DRIBBLE_CLEAR_STEPS):
        path = _flight(pos, vel, s, ahead)  # (ahead + 1, 3)
        closest = (_capsule_gap(path[:, None], starts, ends) - radii)[DRIBBLE_CLEAR_FROM:].min(initial=np.inf)
        if closest >= s.ball_radius + DRIBBLE_LEG_MARGIN:
            return
        if closest > best_clearance:
            best, best_clearance = vel[:2].copy(), closest
        spot = spot + out * DRIBBLE_CLEAR_STEP_M
        vel[:2] = (spot - pos[:2]) / max(down + BOUNCE_FRICTION * up, 1e-3)
    vel[:2] = best


def _flight(pos, vel, s, frames: int) -> np.ndarray:
    """(frames + 1, 3) centres of a free ball from pos, vel: gravity, floor bounces."""
    p, v, floor = np.array(pos, dtype=float), np.array(vel, dtype=float), s.floor + s.ball_radius
    out = [p.copy()]
    for _ in range(frames):
        v[2] -= s.gravity * FRAME_S
        p += v * FRAME_S
        if p[2] < floor:
            p[2] = floor + (floor - p[2]) * s.restitution
            if v[2] < 0:
                v[2], v[:2] = -v[2] * s.restitution, v[:2] * BOUNCE_FRICTION
        out.append(p.copy())
    return np.array(out)


def _capsule_gap(points, a, b) -> np.ndarray:
    """Distances (...) of points to the segments a-b (broadcast)."""
    ab = b - a
    t = clip(np.add.reduce((points - a) * ab, axis=-1) / np.maximum(np.add.reduce(ab * ab, axis=-1), 1e-12), 0, 1)
    return length(points - (a + t[..., None] * ab))


def dribble_release_speed(height: float, apex: float, s) -> float:
    """The downward speed (m/s, >= 0) a ball pushed at centre height `height` needs to bounce back up
    to centre height `apex` (the pushing hand) with the floor's `restitution`:
    e^2 (v^2 + 2 g d0) = 2 g da, d measured from where the centre is on the floor."""
    rest = s.floor + s.ball_radius
    d0, da = max(height - rest, 0.0), max(apex - rest, 0.0)
    e2 = max(s.restitution, 1e-3) ** 2
    return math.sqrt(max(2.0 * s.gravity * (da / e2 - d0), 0.0))


def _steal(st, s, frame: _Frame, owner, shared: SharedBall):
    """A stealing palm (not the owner's) within the catch radius of the shared ball takes it."""
    n = len(st.root_pos)
    stealers = (st.steal_weight >= STEAL_TAKES) & (np.arange(n) != (-1 if owner is None else owner))
    if not stealers.any():
        return owner
    pos = st.ball_pos[0]
    hands = frame.palms[np.arange(n), st.steal_side]
    gap = np.where(stealers, length(hands - pos), np.inf)
    if gap.min() >= s.catch_radius:
        return owner
    if owner is not None:
        st.steal_block[owner] = s.steal_cooldown_s
    owner = int(np.argmin(gap))
    shared.handover_left = s.handover_s
    shared.handover_offset = pos - hands[owner]
    st.shoot_time[owner] = 0.0
    st.since_release[:] = NEVER_S
    return owner


def ballistic(st, s, i: int) -> None:
    """Ball `i` in free flight for one frame: gravity, floor bounces, rolling."""
    floor = s.floor + s.ball_radius
    v = st.ball_vel[i]
    v[2] -= s.gravity * FRAME_S
    st.ball_pos[i] += v * FRAME_S
    if st.ball_pos[i, 2] < floor:
        st.ball_pos[i, 2] = floor + (floor - st.ball_pos[i, 2]) * s.restitution
        if v[2] < 0:
            v[2] = -v[2] * s.restitution
            v[:2] *= BOUNCE_FRICTION
        if abs(v[2]) < ROLL_SPEED:
            v[2] = 0.0
            st.ball_pos[i, 2] = floor
    if st.ball_pos[i, 2] <= floor + 1e-6 and v[2] == 0.0:
        v[:2] *= max(1.0 - ROLLING_RESISTANCE * FRAME_S, 0.0)


def push_out_of_torso(st, rig, s, shared: bool) -> None:
    """Every ball out of its character's torso (a shared ball: out of every torso in turn)."""
    if rig.neck is None or rig.root_in_posture is None:
        return
    a = st.g_pos[:, rig.root_joint]
    b = st.g_pos[:, rig.neck]
    if not shared:
        st.ball_pos[:] = _out_of_torso(s, st.ball_pos, a, b, st.root_yaw)
        return
    ball = st.ball_pos[:1].copy()
    for k in range(len(a)):
        ball = _out_of_torso(s, ball, a[k:k + 1], b[k:k + 1], st.root_yaw[k:k + 1])
    st.ball_pos[:] = ball


def leg_capsules(st, rig, s):
    """(N, K, 3) starts, (N, K, 3) ends and (K,) radii of every character's leg capsules: thigh
    (hip to knee) and shin (knee to ankle) of each leg the rig has."""
    if not len(rig.leg_chains):
        return None
    upper, middle, end = rig.leg_chains.T
    a = np.concatenate([st.g_pos[:, upper], st.g_pos[:, middle]], axis=1)
    b = np.concatenate([st.g_pos[:, middle], st.g_pos[:, end]], axis=1)
    radii = np.concatenate([np.full(len(upper), s.thigh_radius), np.full(len(upper), s.shin_radius)])
    return a, b, radii


def push_out_of_legs(st, rig, s, shared: bool, controlled=None) -> None:
    """Every ball out of its character's leg capsules (a shared ball: out of everyone's). A loose ball
    has its velocity into a leg reflected with `leg_restitution`; the ball a character controls
    (`controlled` (N,) bool: its own ball, or the shared ball it owns) only slides past its own legs,
    its flight kept: the network's legs do not know where the ball is, and a dribble a leg swings a
    few cm into would be knocked away for good (every lost ball of the evaluation runs was, 1.3-5.8
    m/s from one leg hit; docs/runtime.md "The ball")."""
    legs = leg_capsules(st, rig, s)
    if legs is None:
        return
    a, b, radii = legs
    n = len(a)
    keeps = np.zeros(n, dtype=bool) if controlled is None else np.asarray(controlled, dtype=bool)
    rows = [np.arange(n)] if not shared else [np.array([k]) for k in range(n)]
    ball, vel = (st.ball_pos, st.ball_vel) if not shared else (st.ball_pos[:1].copy(), st.ball_vel[:1].copy())
    for k in rows:
        fwd = yaw_vec(st.root_yaw[k])
        at = slice(None) if shared else k  # (the shared ball's one row, or each character's own)
        for c in range(len(radii)):
            ball[at], moved = out_of_capsule(ball[at], vel[at], a[k, c], b[k, c], radii[c] + s.ball_radius,
                                             s.leg_restitution, fwd, level=keeps[k])
            vel[at] = np.where(keeps[k][:, None], vel[at], moved)
    if shared:
        st.ball_pos[:], st.ball_vel[:] = ball, vel


def out_of_capsule(ball, vel, a, b, need: float, restitution: float, forward, level=None):
    """Balls (M, 3) with velocities (M, 3) out of the capsules a-b (M, 3) whose surface is `need`
    from the axis: moved onto it along the nearest way out (on the axis itself: `forward` (M, 2),
    made square to the axis), the velocity's part into the capsule reflected times `restitution`.
    Balls `level` (M,) bool move out sideways only, their height kept (a ball the character
    controls: a sloped thigh or a hip joint's end pressed a held ball down by 2-5 cm a frame, a
    dip the hands then lifted it out of, in mid-air), unless the way out is mostly up or down."""
    ab = b - a
    t = clip(np.add.reduce((ball - a) * ab, axis=-1) / np.maximum(np.add.reduce(ab * ab, axis=-1), 1e-12), 0, 1)
    closest = a + t[:, None] * ab
    d = ball - closest
    dist = length(d)
    inside = dist < need
    if not inside.any():
        return ball, vel
    fwd = np.concatenate([forward, np.zeros((len(forward), 1))], axis=-1)
    axis = unit(ab)
    fwd = unit(fwd - np.sum(fwd * axis, axis=-1, keepdims=True) * axis)
    normal = np.where((dist > 1e-6)[:, None], d / np.maximum(dist, 1e-9)[:, None], fwd)
    ball, vel = np.array(ball), np.array(vel)
    out = closest + normal * need
    if level is not None and np.any(level):
        # Sideways along the normal's level part, as far as takes the ball out: the distance from
        # the axis grows by the level part's length per metre moved that way.
        side = length(normal[:, :2])
        level = np.asarray(level, dtype=bool) & (side > LEVEL_MIN)
        if level.any():
            flat = np.concatenate([normal[:, :2] / np.maximum(side, 1e-9)[:, None], np.zeros((len(ball), 1))], axis=-1)
            out = np.where(level[:, None], ball + flat * ((need - dist) / np.maximum(side, 1e-9))[:, None], out)
    ball[inside] = out[inside]
    into = np.sum(vel * normal, axis=-1)
    hit = inside & (into < 0)
    vel[hit] -= (1.0 + restitution) * into[hit, None] * normal[hit]
    return ball, vel


def _out_of_torso(s, ball, a, b, yaw):
    """Balls (M, 3) moved out of the capsules from a to b (M, 3) (the hips to the neck)."""
    ab = b - a
    t = clip(np.add.reduce((ball - a) * ab, axis=-1) / np.maximum(np.add.reduce(ab * ab, axis=-1), 1e-9), 0, 1)
    closest = a + t[:, None] * ab
    d = ball - closest
    dist = length(d)
    need = s.torso_radius + s.ball_radius
    inside = dist < need
    if not inside.any():
        return ball
    # On the axis itself: out of the front of the body, square to the axis.
    fwd = np.concatenate([yaw_vec(yaw), np.zeros((len(yaw), 1))], axis=-1)
    axis = unit(ab)
    fwd = unit(fwd - np.sum(fwd * axis, axis=-1, keepdims=True) * axis)
    direction = np.where((dist > 1e-6)[:, None], d / np.maximum(dist, 1e-9)[:, None], fwd)
    out = np.array(ball)
    out[inside] = closest[inside] + direction[inside] * need
    return out
