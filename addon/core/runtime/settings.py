"""`ControllerSettings`: every number of the run-time loop, in one dataclass."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..ball import BALL_RADIUS_M
from ..ballsolve import GRAVITY
from ..control_mapping import TURN_RATE_MAX


@dataclass
class ControllerSettings:
    """Every number of the run-time loop (defaults: the reference where it gives one)."""

    walk_speed: float = 1.5  # m/s at full stick (CMU data: median 0.96, 90 % 1.56 m/s)
    sprint_speed: float = 3.0  # m/s at full stick with sprint 1
    turn_rate: float = TURN_RATE_MAX  # heading rate at turn = 1, rad/s (core.control_mapping: 2 pi)
    spin_rate: float = math.radians(540.0)  # facing rate at spin = 1, rad/s
    # PFNN-style blend of the target into the predicted future: weight 1 - (1 - tau)^bias at tau in (0, 1] s.
    position_bias: float = 4.0
    direction_bias: float = 4.0
    velocity_bias: float = 4.0
    action_bias: float = 4.0
    pivot_bias: float = 1.0
    control_strength: float = 1.0  # 0: the network's own future, 1: the full blend
    posture_blend: float = 0.5  # weight of the prediction against previous + velocity / 30 (reference 0.5)
    posture_blend_limit: float = 0.1  # m: the extrapolation's pull on a bone is capped at this
    # Root motion * (1 - clip((stand - from) / (1 - from))). The reference fades from 0; the Stand value
    # lags a start by ~0.5 s, so fading only above 0.5 starts 0.5 s sooner (docs/runtime.md).
    stand_fade_from: float = 0.5
    # The root's travel velocity closes this share of its gap to the commanded one each frame (0: the
    # network's root motion as predicted, the paper's; 1: the root goes at the command): the
    # network's first stride from standing is the data's, 75-80 % of the speed for 0.5-1 s, and its
    # walk overshoots the stick. The legs follow through the foot locks (docs/runtime.md "Root motion").
    root_follow: float = 0.6
    foot_ik: bool = True
    contact_threshold: float = 0.5
    ball_contact_threshold: float = 0.1  # ball-floor contact: the ball is snapped to the floor smoothly up to this
    # Letting go: the lock follows the network's toe back as the toe lifts (fully by lock_lift_m above
    # where it was locked), at most over lock_blend_out_s, and after lock_hold_s whatever the height.
    lock_blend_out_s: float = 0.3
    lock_blend_in_s: float = 0.4  # a lock brings the foot down onto the floor over this ...
    plant_release_s: float = 0.15  # ... and letting go lifts it back to the network's height over this
    lock_lift_m: float = 0.05
    lock_hold_s: float = 0.4
    # A planted foot the leg cannot reach down to lowers the hips, by up to max_hip_drop_m, at most this fast.
    max_hip_drop_m: float = 0.0  # off by default: it planted the feet but raised skating and mean jerk (docs/evaluation.md)
    hip_drop_speed: float = 0.1
    max_leg_extension: float = 0.975  # of the leg's length (the network's own legs: 99 % below 0.975)
    # A planted foot the leg cannot hold at max_leg_extension first rolls onto its ball (the heel
    # rises, the toes stay), by up to this much, before its lock slides. (In the CMU clips the foot
    # pitches up by a median 40 degrees within a foot contact, 59 at the 90th percentile.)
    max_heel_roll_deg: float = 40.0
    # A lock never holds the toe farther than this (on the floor) from where the network puts it: a
    # contact predicted on for too long otherwise drags a leg far behind a moving body. Past it the
    # foot steps (lets go and swings after the network's toe; a spin's pivot foot slides instead).
    lock_max_offset_m: float = 0.12
    step_s: float = 0.2  # a step's swing after the toe takes this long
    # Letting go, a foot the network does not lift is lifted on an arc as it travels back to the
    # network's toe (its lowest sole point mid-way at least release_lift_per_m times the distance up,
    # at least release_lift_min_m, at most release_lift_max_m), so a released foot swings through the
    # air, not along the floor. (Every swing of the CMU clips lifts the toe 4.1-5.5 cm or more above
    # its own floor, 5th percentile per step length, even a 5-15 cm step; the ballplay capture's
    # 15-70 cm steps 2.0-4.4 cm, median: 3 cm is below both.)
    release_lift_per_m: float = 0.15
    release_lift_min_m: float = 0.03
    release_lift_max_m: float = 0.12
    # A foot the network sweeps over the floor unlocked (its end moving faster than swing_speed_m_s[0]
    # horizontally, fully from [1]) is lifted so that its lowest sole point clears the floor by
    # swing_clearance_m: a swinging foot does not scrape along the floor (the skating measure's 2.5 cm).
    swing_clearance_m: float = 0.03
    swing_speed_m_s: tuple = (0.5, 1.5)
    ball_radius: float = BALL_RADIUS_M
    restitution: float = 0.85
    gravity: float = GRAVITY
    ball_weight_min: float = 0.05  # the network's ball weight below which it has let the ball go
    catch_radius: float = 0.35  # palm to ball centre for a catch
    catch_delay_s: float = 0.5  # no catch this soon after a release
    # A shoot press arms a shot for shot_window_s: the ball leaves at the top of the lift (risen
    # shot_lift_m since the press and on its way back down), when the network lets go, rising above
    # shot_release_height, or at the window's end.
    shot_window_s: float = 1.2
    shot_lift_m: float = 0.1
    shot_release_height: float = 1.9
    torso_radius: float = 0.13  # capsule from the hips to the neck the ball cannot enter
    # Legs: capsules along the thigh (hip to knee) and the shin (knee to ankle) the ball cannot enter;
    # a ball pushed out has the part of its velocity into the leg reflected (times leg_restitution).
    thigh_radius: float = 0.02
    shin_radius: float = 0.015
    leg_restitution: float = 0.0
    # A ball obeys physics unless a hand holds it: a palm predicting contact within hand_hold_m of the
    # ball's surface holds it fully, none from hand_reach_m on (within it the arm's IK reaches for the
    # ball first, then the ball moves with the hand); the grip takes hold over grip_blend_s.
    hand_hold_m: float = 0.04
    hand_reach_m: float = 0.55
    grip_blend_s: float = 0.12
    # The arm IK onto the ball moves the palm at most this far; only a palm within hand_hold_m + this
    # of its surface moves the ball (nearer, the arm brings it on; farther, it reaches, the ball flies on)
    hand_ik_max_m: float = 0.4
    # An armed shot whose ball is out of the hands (held under pick_up_below) and below both palms
    # picks it up: the hands reach this far for it and the arm's IK brings a palm this far onto it,
    # until they hold it (pick_up_held): the network lifts its hands for the gather at the press,
    # wherever the ball is (traced: 37-48 cm above a dribble's bounce top, no shot released).
    shot_reach_m: float = 0.8
    shot_ik_max_m: float = 0.6
    pick_up_below: float = 0.2
    pick_up_held: float = 0.9
    hand_ik_blend_s: float = 0.2  # the arm IK onto a held ball follows the grip at most this fast (0 to 1)
    free_ball_physics: bool = True  # False: a controlled ball follows the network wherever the hands are
    # A dribbling push is as fast as the bounce back up to the hand needs, and aimed clear of the legs;
    # the ball comes back up dribble_rise_m above where the hand took it (still rising into it).
    dribble_return: bool = True
    dribble_rise_m: float = 0.05
    floor: float = 0.0
    # Dribble interaction: pivot height and momentum for dribble_height / dribble_frequency 0..1
    # (0.5 = the CMU dribbling mean: 0.64 m and 1.68 m/s).
    pivot_height: tuple = (0.34, 0.94)
    pivot_momentum: tuple = (0.9, 2.5)
    warmup_s: float = 1.0  # neutral frames run at reset so the first pose is settled (without the style)
    style_fade_in_s: float = 0.5  # after the warm-up the style's noise fades in over this (0: at once)
    # A style keeps control: its noise fades out while the character's velocity misses the command by
    # more than the first (m/s; none left from the second; (inf, inf): never) and comes back over
    # style_recover_s once it follows.
    style_velocity_error: tuple = (0.3, 0.8)
    style_recover_s: float = 1.0
    # Spin (the triggers): the spin drives the root's facing itself, the character turning rigidly about
    # the planted foot (standing) or the root (moving), the travel velocity kept in the world.
    spin_ramp_s: float = 0.1  # the spin's angular speed (and its weight) ramps in over this ...
    spin_blend_out_s: float = 0.25  # ... and its weight back to the network's own root motion over this
    spin_velocity_tau_s: float = 0.5  # the world travel velocity held in a spin follows the stick this slowly
    spin_pivot_speed: float = 0.5  # m/s: slower spins pivot on the planted foot, faster ones about the root
    spin_swing_lift_m: float = 0.06  # the free foot is lifted this much while the body pivots on the other
    spin_pivot_reach_m: float = 0.5  # a planted foot farther than this from the root is no pivot
    # Several characters, one ball (`Controller(..., shared_ball=True)` or this): the owner plays as alone,
    # the others defend (they see the ball where it is; their ball outputs do not move it).
    shared_ball: bool = False
    steal_reach_m: float = 1.3  # steal: the ball within this, horizontally, of the stealing shoulder
    steal_blend_in_s: float = 0.15  # the arm IK to the ball blends in over this ...
    steal_blend_out_s: float = 0.2  # ... and out over this
    handover_s: float = 0.25  # a stolen ball goes from the stealer's palm to its network's ball over this
    steal_cooldown_s: float = 0.5  # who just lost the ball cannot steal it back this soon

