"""Ball reconstruction for mocap without a ball (all public basketball mocap, CMU included).

The hands tell where the ball must have been: a dribbling hand pushes down and lets go when it
starts to brake (its downward speed peaks), the ball falls, bounces off the floor with restitution
and meets a hand again; two palms close together hold it; a hold that rises above the head ends in
a shot. The solver turns those events into a physically consistent track:

- possession: the ball centre sits one radius out along the palm normal (one hand) or between the
  palms (hold), so the hand-ball distance is 0 there; after a dribble push's speed peak it rolls off
  the fingertips on its own ballistic path;
- flight between a release and the next catch: a gravity parabola down to a floor bounce and a
  parabola up, solved exactly through both end points; the catch frame is chosen among candidate
  frames to best match the hand's velocity at release and at the catch (no impulse from nowhere);
- after the last release: a final catch by either hand when a flight agrees with that hand, else
  free ballistic flight with bounces until the clip ends; after a hold the hand that kept the ball
  carries it (the other hand's motion is no dribble).
Frames no event explains are left NaN and reported as unsolved ranges, never faked.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ball import BALL_RADIUS_M
from .contacts import BodyPoints, debounce, intervals

GRAVITY = 9.81
FLIGHT_MIN_S = 0.15  # shortest dribble flight (release to catch)
FLIGHT_MAX_S = 1.5
CONTACT_MIN_S = 0.06  # shortest time a hand keeps the ball before pushing again
RELEASE_SPEED_MIN = 0.5  # m/s downward palm speed that counts as a dribble push
DRIBBLE_HEIGHT_MAX = 1.35  # m above the floor: higher hands do not dribble
ACTIVITY_MIN = 0.25  # m/s RMS vertical palm speed over +-0.4 s for a dribbling hand
ACTIVITY_RATIO_MIN = 1.4  # ... and clearly more than the other hand (running pumps both arms alike)
HOLD_MARGIN = 0.06  # m: both palms within radius + this of one sphere centre hold the ball
HOLD_MIN_S = 0.1
HOLD_FIT_STEPS = 5
HOLD_GAP_S = 0.1  # palms parting for less than this keep the hold (marker noise, regrips)
# A ball held between two palms is rigid: their distance stays about constant. Palms closing or
# parting faster than this (median over the run) pass a ball between them, as under a crossover
# dribble's low bounce, and hold nothing (ballplay: real holds 0.02-0.64 m/s, crossovers 0.74-2.05).
HOLD_SPAN_RATE_MAX = 0.7
RESTING_HEIGHT = 0.1  # m above a resting ball's centre: a possession that starts this low picked it up
GRIP_SEARCH_S = 0.5  # ... or comes down that low within this long (palms closing above the ball)
SHOT_HEIGHT = 1.4  # m above the floor: a hold that ends this high and rising is a shot
SHOT_RISE = 1.0  # m/s upward ball speed at the end of the hold
RELEASE_FIT_S = 0.05  # the release velocity: slope of the held ball over this long before the release
SHOT_FLIGHT_MAX_S = 1.0  # after this (or once it falls back to release height) a shot meets rim or board
# The hands show where a throw leaves, not how fast: the fingertips' speed at the flick was 1.4-2.6 m/s
# below the tracked ball's on the ballplay layup and shot. So a throw's flight is known only this
# long past its release (0.1-0.25 m of doubt); after it the frames are reported unsolved.
THROW_KNOWN_S = 0.1
RELEASE_SPEED_MAX = 12.0
CATCH_REACH = 0.15  # m: a free ball coming back this close to the dribbling hand is caught
FINGER_REACH_M = 0.1  # a pushed ball leaves the fingertips once this far ahead of the braking palm
FLIGHT_COST_MAX = 2.0  # m/s: a flight whose end velocities miss the hands' by more is no flight
# Flight cost: release vertical speed mismatch + these weights x horizontal release / catch mismatch.
W_RELEASE_XY, W_CATCH = 0.5, 0.5
MAX_DROPPED_PUSHES = 3  # unconfirmed first pushes dropped before the clip is solved as it comes
CARRY_TEST_S = 0.1  # after a hold, the hand whose ball stays within CATCH_REACH this long carries it


@dataclass
class BallSettings:
    radius: float = BALL_RADIUS_M
    restitution: float = 0.85  # a regulation ball dropped from 1.8 m bounces to 1.2-1.4 m
    # Horizontal speed kept through a bounce. A hollow ball (I = 2/3 m r^2) that grips the floor
    # leaves it rolling: v' = v / (1 + 2/3) = 0.6 v. Tracked dribble bounces keep 0.4-0.7 (median 0.5).
    bounce_grip: float = 0.6
    gravity: float = GRAVITY


@dataclass
class BallSolution:
    positions: np.ndarray  # (F, 3), NaN where unsolved
    holder: np.ndarray  # (F,) 0 left hand, 1 right hand, 2 both, -1 flight, -2 unsolved
    events: list = field(default_factory=list)  # (frame, kind, hand) kinds: catch, release, shot, hold
    flights: list = field(default_factory=list)  # (release frame, end frame, bounce frames...) per flight
    unsolved: list = field(default_factory=list)  # [start, end] inclusive frame ranges
    notes: list = field(default_factory=list)
    resting: np.ndarray | None = None  # (F,) bool: lying still on the floor (no hand has it, one may touch it)

    @property
    def solved_fraction(self) -> float:
        return float(np.mean(self.holder != -2)) if len(self.holder) else 0.0


def _smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    radius = max(int(3 * sigma_frames), 1)
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / max(sigma_frames, 1e-6)) ** 2)
    k /= k.sum()
    pad = np.pad(x, [(radius, radius)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    return np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 0, pad)


def _local_minima(x: np.ndarray) -> np.ndarray:
    return np.flatnonzero((x[1:-1] < x[:-2]) & (x[1:-1] <= x[2:])) + 1


class _Solver:
    def __init__(self, points: BodyPoints, fps: float, settings: BallSettings, dropped: frozenset = frozenset()):
        self.dropped = dropped  # push frames found unconfirmed by an earlier solve: not pushes
        self.p = points
        self.fps = fps
        self.s = settings
        self.frames = len(points.palms)
        self.pos = np.full((self.frames, 3), np.nan)
        self.holder = np.full(self.frames, -2, dtype=np.int64)
        self.sol = BallSolution(self.pos, self.holder, resting=np.zeros(self.frames, dtype=bool))
        sigma = 0.02 * fps
        self.vel = _smooth(points.palm_velocity, sigma)  # (F, 2, 3)
        self.height = points.height(points.palms)  # (F, 2)
        self.held = points.held_ball(settings.radius)  # (F, 2, 3) a ball in each hand
        self.tip_vel = _smooth(points.tip_velocity, sigma)  # (F, 2, 3)
        self.last_push = None  # push frame of the last dribble (its release comes a few frames later)

    # ---- where the ball is while a hand (or both) has it ----
    def hand_ball(self, hand: int, frames) -> np.ndarray:
        """Centre of the ball held in one hand: one radius out along the palm normal."""
        return self.held[frames, hand]

    def hold_ball(self, frames) -> np.ndarray:
        """Centre of the sphere both palms hold: from midway between the two one-hand centres, a
        few fixed-point steps to where the sphere's surface touches both palms (least squares)."""
        centre = self.held[frames].mean(axis=1)
        palms = self.p.palms[frames]
        for _ in range(HOLD_FIT_STEPS):
            out = centre[:, None] - palms
            dist = np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-9)
            centre = centre + np.mean((self.s.radius - dist) * out / dist, axis=1)
        # Palms more than a ball's width apart: it rests against the nearer one (touching a hand).
        out = centre[:, None] - palms
        dist = np.linalg.norm(out, axis=-1)
        near = np.argmin(dist, axis=1)
        rows = np.arange(len(centre))
        apart = np.linalg.norm(palms[:, 0] - palms[:, 1], axis=-1) > 2 * self.s.radius
        gap = np.where(apart, np.maximum(dist[rows, near] - self.s.radius, 0.0), 0.0)
        return centre - (gap / np.maximum(dist[rows, near], 1e-9))[:, None] * out[rows, near]

    # ---- event detection ----
    def holds(self) -> list[list[int]]:
        """Runs where one sphere touches both palms. A hold starts where each palm is within radius +
        HOLD_MARGIN of the centre midway between the one-hand centres (those centres within
        2 HOLD_MARGIN) and the palms face each other (two palms facing the same way, as they pass
        over a crossover dribble, hold nothing between them). It lasts while the palms stay close
        enough for one ball to touch both (2 (radius + HOLD_MARGIN) apart), whichever way the hands
        turn on it. Both need palm normals measured from finger bases."""
        gap = int(round(HOLD_GAP_S * self.fps))
        apart = np.linalg.norm(self.held[:, 0] - self.held[:, 1], axis=-1)
        grip = apart < 2 * HOLD_MARGIN
        keep = grip
        if self.p.measured_normals:  # the hand-bone fallback's normals point down: no facing, no turning
            grip &= np.sum(self.p.palm_normals[:, 0] * self.p.palm_normals[:, 1], axis=-1) < 0
            span = np.linalg.norm(self.p.palms[:, 0] - self.p.palms[:, 1], axis=-1)
            keep = (span <= 2 * (self.s.radius + HOLD_MARGIN)) | grip
        grip = debounce(grip, gap, 1)
        keep = debounce(keep | grip, gap, 1)
        runs = [r for r in intervals(keep) if grip[r[0]:r[1] + 1].any()]
        runs = [[int(s + np.argmax(grip[s:e + 1])), e] for s, e in runs]
        span_rate = np.abs(np.gradient(np.linalg.norm(self.p.palms[:, 0] - self.p.palms[:, 1], axis=-1))) * self.fps
        return [[s, e] for s, e in runs
                if (e - s + 1) >= HOLD_MIN_S * self.fps and np.median(span_rate[s:e + 1]) <= HOLD_SPAN_RATE_MAX]

    def dribble_releases(self, hold_mask: np.ndarray) -> list[tuple[int, int, bool]]:
        """(push frame, hand, dominant) of each dribble push: the hand's downward speed peak.

        A pushing hand moves more than the other. `dominant`: clearly more (running pumps both arms
        alike, so a push by a hand not known to have the ball needs it); a hand that carries the ball
        may push without it, as in a crossover under the leg where both hands work."""
        vz = self.vel[..., 2]
        half = int(0.4 * self.fps)
        activity = np.sqrt(_smooth(vz ** 2, half / 2))  # (F, 2)
        releases = []
        for hand in (0, 1):
            # A clip may start mid-push: its speed peak is then at frame 0.
            edge = [0] if len(vz) > 1 and vz[0, hand] < vz[1, hand] else []
            for f in [*edge, *_local_minima(vz[:, hand])]:
                if (activity[f, hand] >= max(ACTIVITY_MIN, activity[f, 1 - hand]) and vz[f, hand] <= -RELEASE_SPEED_MIN
                        and self.height[f, hand] <= DRIBBLE_HEIGHT_MAX and not hold_mask[f]):
                    dominant = activity[f, hand] >= ACTIVITY_RATIO_MIN * activity[f, 1 - hand]
                    releases.append((int(f), hand, bool(dominant)))
        releases.sort()
        kept = []  # one push per stroke: of pushes closer than the shortest cycle keep the stronger
        for f, hand, dominant in releases:
            if kept and f - kept[-1][0] < (FLIGHT_MIN_S + CONTACT_MIN_S) * self.fps:
                stronger = vz[f, hand] < vz[kept[-1][0], kept[-1][1]]
                if (dominant, stronger) > (kept[-1][2], not stronger):  # a dominant push first, then the stronger
                    kept[-1] = (f, hand, dominant)
                continue
            kept.append((f, hand, dominant))
        return [k for k in kept if k[0] not in self.dropped]

    # ---- flights ----
    def solve_flight(self, release: int, start_pos, start_vel_hand, candidates, target_fn, target_vel_fn):
        """Best catch frame among `candidates` for a one-bounce flight from `start_pos` at `release`.

        For each candidate the fall time t1 to the bounce solves, with the rise after it, the
        vertical motion exactly; the cost is how well the release and catch velocities match the
        hands'. Returns (catch frame, vz0, t1, v_xy) or None.
        """
        g, e = self.s.gravity, self.s.restitution
        cands = np.asarray(candidates)
        if len(cands) == 0:
            return None
        T = (cands - release) / self.fps
        targets = target_fn(cands)  # (C, 3)
        floor_z = self.bounce_height(start_pos, targets)  # (C,) ball centre at the bounce
        a = start_pos[2] - floor_z
        c = targets[:, 2] - floor_z
        grid = np.linspace(1e-3, 1 - 1e-3, 200)[None] * T[:, None]  # (C, G) candidate fall times
        t2 = T[:, None] - grid
        u = e * (g * grid / 2 + a[:, None] / grid)
        f = u * t2 - g * t2 ** 2 / 2 - c[:, None]
        sign_change = (f[:, :-1] > 0) & (f[:, 1:] <= 0)
        ok = sign_change.any(axis=1) & (c >= 0) & (a >= 0)
        if not ok.any():
            return None
        k = np.argmax(sign_change, axis=1)
        rows = np.arange(len(cands))
        f0, f1 = f[rows, k], f[rows, k + 1]
        t1 = grid[rows, k] + (grid[rows, k + 1] - grid[rows, k]) * f0 / np.where(f0 - f1 == 0, 1, f0 - f1)
        vz0 = (g * t1 ** 2 / 2 - a) / t1
        u = e * (g * t1 / 2 + a / t1)
        vz_catch = u - g * (T - t1)
        # Horizontal: v before the bounce, bounce_grip * v after it, ending at the target.
        v_xy = (targets[:, :2] - start_pos[:2]) / (t1 + self.s.bounce_grip * (T - t1))[:, None]
        hand_catch = target_vel_fn(cands)
        cost = (np.abs(vz0 - start_vel_hand[2]) + W_RELEASE_XY * np.linalg.norm(v_xy - start_vel_hand[:2], axis=-1)
                + W_CATCH * np.abs(vz_catch - hand_catch[:, 2]))
        cost = np.where(ok & (np.abs(vz0) <= RELEASE_SPEED_MAX), cost, np.inf)
        best = int(np.argmin(cost))
        if not np.isfinite(cost[best]):
            return None
        return (int(cands[best]), float(vz0[best]), float(t1[best]), v_xy[best], float(floor_z[best]),
                float(cost[best]))

    def bounce_height(self, start_pos, targets) -> np.ndarray:
        """Ball-centre height at a floor bounce halfway between start and target (floor may tilt)."""
        mid = 0.5 * (np.asarray(start_pos)[None, :2] + np.atleast_2d(targets)[:, :2])
        return self.p.floor_at(mid) + self.s.radius

    def clamp_to_floor(self, frames):
        lowest = self.p.floor_at(self.pos[frames]) + self.s.radius
        self.pos[frames, 2] = np.maximum(self.pos[frames, 2], lowest)

    def write_flight(self, release: int, catch: int, start_pos, vz0: float, t1: float, v_xy, floor_z: float):
        g, e = self.s.gravity, self.s.restitution
        frames = np.arange(release + 1, catch)
        tau = (frames - release) / self.fps
        a = start_pos[2] - floor_z
        u = e * (g * t1 / 2 + a / t1)
        down = start_pos[2] + vz0 * tau - g * tau ** 2 / 2
        up = floor_z + u * (tau - t1) - g * (tau - t1) ** 2 / 2
        z = np.where(tau <= t1, down, up)
        travel = np.where(tau <= t1, tau, t1 + self.s.bounce_grip * (tau - t1))
        self.pos[frames, :2] = start_pos[:2] + v_xy * travel[:, None]
        self.pos[frames, 2] = z
        self.clamp_to_floor(frames)
        self.holder[frames] = -1
        self.sol.flights.append((release, catch, release + t1 * self.fps))

    def write_free_flight(self, release: int, start_pos, velocity, end: int):
        """Ballistic flight with bounces from `release` to frame `end`; each bounce keeps the vertical
        speed times the restitution and the horizontal speed times the grip."""
        g, e = self.s.gravity, self.s.restitution
        frames = np.arange(release + 1, end + 1)
        if len(frames) == 0:
            return
        z0, vz, t0 = start_pos[2], float(velocity[2]), 0.0
        xy0, vxy = np.asarray(start_pos[:2], dtype=float), np.asarray(velocity[:2], dtype=float)
        times = (frames - release) / self.fps
        xy = np.empty((len(times), 2))
        z = np.empty_like(times)
        bounces = []
        remaining = np.ones(len(times), dtype=bool)
        while remaining.any():
            a = z0 - (self.p.floor_at(xy0) + self.s.radius)
            t_hit = (vz + np.sqrt(vz ** 2 + 2 * g * max(a, 0.0))) / g  # this arc's time to the floor
            # The floor under where this arc comes down (one refinement is plenty for a floor tilt).
            floor_z = self.p.floor_at(xy0 + vxy * t_hit) + self.s.radius
            a = z0 - floor_z
            t_hit = (vz + np.sqrt(vz ** 2 + 2 * g * max(a, 0.0))) / g
            seg = remaining & (times - t0 <= t_hit)
            tt = times[seg] - t0
            z[seg] = z0 + vz * tt - g * tt ** 2 / 2
            xy[seg] = xy0 + vxy * tt[:, None]
            remaining &= ~seg
            v_hit = vz - g * t_hit
            xy0 = xy0 + vxy * t_hit
            t0 += t_hit
            z0, vz, vxy = floor_z, -e * v_hit, vxy * self.s.bounce_grip
            bounces.append(release + t0 * self.fps)
            if vz < 0.3:  # too slow to bounce again: it rolls on
                tt = times[remaining] - t0
                xy[remaining] = xy0 + vxy * tt[:, None]
                z[remaining] = -np.inf  # rolling: clamped onto the floor below
                break
        self.pos[frames, :2] = xy
        self.pos[frames, 2] = z
        self.clamp_to_floor(frames)
        self.holder[frames] = -1
        self.sol.flights.append((release, end + 1, *bounces[:-1]))

    def release_velocity(self, frame: int) -> np.ndarray:
        """The ball's velocity as the hands let go: slope of its held track just before `frame`."""
        lo = max(frame - max(int(round(RELEASE_FIT_S * self.fps)), 2), 0)
        t = np.arange(lo, frame + 1) / self.fps
        return np.polyfit(t, self.pos[lo:frame + 1], 1)[0] if len(t) >= 2 else np.zeros(3)

    def shot_end(self, release: int, start_pos, velocity) -> int:
        """Last frame of a shot's known flight: until it falls back to its release height or
        SHOT_FLIGHT_MAX_S, after which a rim or backboard we cannot see takes it."""
        g = self.s.gravity
        fall_back = 2 * max(float(velocity[2]), 0.0) / g
        span = min(fall_back, SHOT_FLIGHT_MAX_S)
        return min(release + int(span * self.fps), self.frames - 1)

    def resting_start(self, start: int, kind: str, hand) -> int:
        """A possession that begins low picked the ball up off the floor: it lay where it is lifted.

        Returns the lift frame (the possession starts there) and writes the resting ball before
        it; returns `start` unchanged when the ball was not that low."""
        track = self.hold_ball if kind == "hold" else (lambda c: self.hand_ball(hand, c))
        frames = np.arange(start, min(start + max(int(GRIP_SEARCH_S * self.fps), 1), self.frames))
        height = self.p.height(track(frames)) - self.s.radius
        # The lift starts where the hands stop going down on it (the grip): the lowest point before
        # it is clearly off the floor. Until then the ball rests; hands reaching it do not have it yet.
        # (Palms closing above a ball on the floor start a hold before they reach it.)
        rising = height > np.minimum.accumulate(height) + RESTING_HEIGHT / 2
        up = int(np.argmax(rising)) if rising.any() else len(height)
        grip = int(np.argmin(height[:max(up, 1)]))
        if height[grip] > RESTING_HEIGHT:
            return start
        lift = start + grip
        rest = track(np.array([lift]))[0].copy()
        rest[2] = float(self.p.floor_at(rest)) + self.s.radius
        self.pos[:lift] = rest
        self.holder[:lift] = -1
        self.sol.resting[:lift] = True
        self.sol.events.append((lift, "pick", "both" if kind == "hold" else ("left", "right")[hand]))
        return lift

    def keeper(self, end: int):
        """After a hold ends at `end`: the hand whose ball stays within CATCH_REACH of where the hold
        left it for CARRY_TEST_S (a one-hand carry; the least moving one of two), or None."""
        ahead = np.arange(end + 1, min(end + 1 + max(int(CARRY_TEST_S * self.fps), 1), self.frames))
        if len(ahead) == 0:
            return None
        # How far each hand's ball moves away from where the hold left it, beyond where that hand
        # already had it then (between two palms each one-hand centre is about a radius off).
        drift = (np.linalg.norm(self.held[ahead] - self.pos[end], axis=-1).max(axis=0)
                 - np.linalg.norm(self.held[end] - self.pos[end], axis=-1))
        hand = int(np.argmin(drift))
        return hand if drift[hand] <= CATCH_REACH else None

    def final_catch(self, release: int, start_pos, velocity, dribbling: int):
        """After the last dribble: (hand, flight) of the hand the free ball comes back to (its free
        bounce within CATCH_REACH of the hand), solved like any catch and kept when its end velocities
        agree with that hand's; the other hand only where the dribbling hand has none; else any catch
        frame of the dribbling hand in the clip's rhythm (below). None: it bounces away freely."""
        g = self.s.gravity
        frames = np.arange(release + 1, self.frames)
        tau = (frames - release) / self.fps
        floor_z = float(self.p.floor_at(start_pos)) + self.s.radius
        a = start_pos[2] - floor_z
        t_hit = (velocity[2] + np.sqrt(velocity[2] ** 2 + 2 * g * max(a, 0.0))) / g
        v_up = -self.s.restitution * (velocity[2] - g * t_hit)
        rise = tau - t_hit
        travel = np.where(rise > 0, t_hit + self.s.bounce_grip * rise, tau)
        ball = np.column_stack([start_pos[:2] + velocity[:2] * travel[:, None], floor_z + v_up * rise - g * rise ** 2 / 2])

        def catch(hand, candidates):
            found = self.solve_flight(release, start_pos, velocity, candidates,
                                      lambda c: self.hand_ball(hand, c), lambda c: self.vel[c, hand])
            return (hand, found) if found is not None and found[5] <= FLIGHT_COST_MAX else None

        for hand in (dribbling, 1 - dribbling):
            close = (rise > 0) & (np.linalg.norm(ball - self.hand_ball(hand, frames), axis=-1) < CATCH_REACH)
            if not close.any():
                continue
            reach = int(frames[np.argmax(close)])
            lo, hi = max(release + int(FLIGHT_MIN_S * self.fps), reach - 3), min(reach + 3, self.frames - 1)
            found = catch(hand, np.arange(lo, hi + 1))
            if found is not None:
                return found
        # The release speed is the palm's, slower than the ball on a running dribble, so the free
        # bounce may pass a hand that does catch it: any one-bounce flight to the dribbling hand the
        # hands' velocities agree with as well as a mid-clip catch's, in the dribble's rhythm (no
        # longer than the clip's longest caught flight), with the hand keeping the ball a while
        # (CONTACT_MIN_S) inside the clip. A hand that does not move at all is a capture frozen on
        # its last pose (CMU 06_02 ends with 81 such frames): no evidence of a catch.
        contact = max(int(CONTACT_MIN_S * self.fps), 1)
        longest = max((f[1] - f[0] for f in self.sol.flights), default=0)
        moving = np.linalg.norm(self.p.palm_velocity[frames, dribbling], axis=-1) > 1e-9
        rising = frames[(rise > 0) & (self.height[frames, dribbling] <= DRIBBLE_HEIGHT_MAX) & moving
                        & (frames >= release + int(FLIGHT_MIN_S * self.fps)) & (frames < self.frames - contact)
                        & (frames - release <= longest)]
        return catch(dribbling, rising)

    def throw(self, hands: tuple, lo: int, hi: int, track):
        """(peak, release frame, ball velocity) of a throw by `hands` within frames lo..hi, or None.

        A shot or layup leaves from the fingertips: the last upward speed peak of the fingertips (at
        least SHOT_RISE, the ball at least SHOT_HEIGHT up) is where the fingers flick it; past it the
        ball flies on with that velocity while the hand brakes, and leaves once FINGER_REACH_M ahead of
        where the hand would hold it (`track(frames)`). The frames between follow the ballistic path."""
        hands = list(hands)
        frames = np.arange(lo, hi + 1)
        if len(frames) < 3:
            return None
        tips = self.tip_vel[frames][:, hands]  # (n, k, 3)
        fastest = np.argmax(tips[..., 2], axis=1)
        vz = tips[np.arange(len(frames)), fastest, 2]
        high = self.p.height(track(frames)) >= SHOT_HEIGHT
        peaks = [k for k in range(1, len(frames) - 1)
                 if vz[k] >= SHOT_RISE and high[k] and vz[k] >= vz[k - 1] and vz[k] > vz[k + 1]]
        if not peaks:
            return None
        k = peaks[-1]
        peak = int(frames[k])
        start, velocity = track(np.array([peak]))[0], tips[k, fastest[k]].copy()
        gravity = np.array([0.0, 0.0, self.s.gravity])
        last = peak
        while last < hi:
            tau = (last + 1 - peak) / self.fps
            ball = start + velocity * tau - gravity * tau ** 2 / 2
            if np.linalg.norm(ball - track(np.array([last + 1]))[0]) > FINGER_REACH_M:
                break
            last += 1
            self.pos[last] = ball
        if last == hi and hi == self.frames - 1:
            return None  # still in the hands at the clip's end: no throw seen
        return peak, last, velocity - gravity * (last - peak) / self.fps

    def roll_off(self, push: int, hand: int):
        """(release frame, ball velocity) of a dribble push: past the hand's downward speed peak the
        ball keeps that speed (and gravity) while the palm brakes, and leaves the fingertips once it
        is FINGER_REACH_M ahead of where the palm would hold it. Frames after the peak follow that
        ballistic path (the hand still touching)."""
        start, velocity = self.held[push, hand].copy(), self.vel[push, hand].copy()
        gravity = np.array([0.0, 0.0, self.s.gravity])
        last = push
        while last + 1 < self.frames:
            tau = (last + 1 - push) / self.fps
            ball = start + velocity * tau - gravity * tau ** 2 / 2
            if (np.linalg.norm(ball - self.held[last + 1, hand]) > FINGER_REACH_M
                    or self.p.height(ball) < self.s.radius):
                break
            last += 1
            self.pos[last] = ball
            self.holder[last] = hand
        return last, velocity - gravity * (last - push) / self.fps


class _UnconfirmedFirstPush(Exception):
    """The clip's first possession is a push that no catch confirms: the hand moving down may never
    have had the ball (it lay on the floor, or came from outside the clip). Solve again without it."""


def solve_ball(points: BodyPoints, fps: float, settings: BallSettings = BallSettings()) -> BallSolution:
    dropped = frozenset()
    for _ in range(MAX_DROPPED_PUSHES):
        try:
            return _solve(_Solver(points, fps, settings, dropped))
        except _UnconfirmedFirstPush as unconfirmed:
            dropped = dropped | {unconfirmed.args[0]}
    return _solve(_Solver(points, fps, settings, dropped), confirm=False)


def _solve(sv: "_Solver", confirm: bool = True) -> BallSolution:
    fps, settings = sv.fps, sv.s
    sol = sv.sol
    F = sv.frames
    hold_runs = sv.holds()
    hold_mask = np.zeros(F, dtype=bool)
    for s, e in hold_runs:
        hold_mask[s:e + 1] = True
    # Possessions in time order: ("hand", dominant, push frame, hand) or ("hold", start, end, None).
    possessions = [("hand", dominant, f, h) for f, h, dominant in sv.dribble_releases(hold_mask)]
    possessions += [("hold", s, e, None) for s, e in hold_runs]
    possessions.sort(key=lambda p: p[2])

    prev = None  # (kind, release frame, release pos, ball velocity, hand) of the last possession
    contact_min = max(int(CONTACT_MIN_S * fps), 1)
    for kind, start_hint, end, extra in possessions:  # start_hint: a hold's start, a push's `dominant`
        if prev is not None and prev[0] == "shot":
            sol.notes.append(f"frames {end}: hand motion after the shot at frame {prev[1]} has no ball to hold")
            continue
        if prev is not None and kind == "hand" and prev[0] == "hold_end" and prev[4] not in (None, extra):
            continue  # after a hold the other hand carries the ball: this hand only lets go of it
        if prev is not None and end <= prev[1]:
            continue  # a push while the ball is still rolling off the last one
        if kind == "hand" and not start_hint and not (prev is not None and prev[0] == "hold_end" and prev[4] == extra):
            continue  # both hands move alike and this one is not known to have the ball: no push
        if kind == "hand":
            hand = extra
            target = lambda c, h=hand: sv.hand_ball(h, c)  # noqa: E731
            target_vel = lambda c, h=hand: sv.vel[c, h]  # noqa: E731
            window = (None, end - contact_min)
        else:
            target = sv.hold_ball
            target_vel = lambda c: sv.vel[c].mean(axis=1)  # noqa: E731
            window = (start_hint, min(start_hint + int(0.15 * fps), end))  # palms must be together
        # Where does this possession start?
        if prev is None:
            # A dribble seen first is in the hand from the clip's start; a hold starts where the palms
            # close, with the ball lying on the floor before it when it starts that low, else unknown
            # (a catch of a ball thrown in from outside the clip).
            start = sv.resting_start(0 if kind == "hand" else start_hint, kind, extra)
        elif prev[0] == "hold_end" and kind == "hand":  # the hand that kept the ball after the hold
            start = prev[1] + 1
        elif prev[0] == "hold_end":  # hold to hold: the hand that kept the ball carried it between, if one did
            start = start_hint
            if prev[4] is not None:
                between = np.arange(prev[1] + 1, start)
                sv.pos[between] = sv.hand_ball(prev[4], between)
                sv.holder[between] = prev[4]
        else:
            release = prev[1]
            lo = max(release + int(FLIGHT_MIN_S * fps), window[0] if window[0] is not None else 0)
            hi = min(release + int(FLIGHT_MAX_S * fps), window[1])
            found = sv.solve_flight(release, prev[2], prev[3], np.arange(lo, hi + 1), target, target_vel)
            if found is None or found[5] > FLIGHT_COST_MAX:
                # No flight the hands' velocities agree with: unknown until this hand (or both) has it.
                start = start_hint if kind == "hold" else max(end - contact_min, release + 1)
                if confirm and len(sol.flights) == 0 and sv.last_push is not None and not any(
                        e[1] in ("catch", "hold", "pick") for e in sol.events):
                    raise _UnconfirmedFirstPush(sv.last_push)
                sol.notes.append(f"frames {release + 1}-{start - 1}: no one-bounce flight from the release at "
                                 f"frame {release} meets the hands' velocities at the next catch")
            else:
                start, vz0, t1, v_xy, floor_z, _ = found
                sv.write_flight(release, start, prev[2], vz0, t1, v_xy, floor_z)
                sol.events.append((start, "catch", "both" if kind == "hold" else ("left", "right")[extra]))
        frames = np.arange(start, end + 1)
        if kind == "hand":
            sv.pos[frames] = sv.hand_ball(hand, frames)
            sv.holder[frames] = hand
            release, velocity = sv.roll_off(end, hand)
            sv.last_push = end
            sol.events.append((release, "release", ("left", "right")[hand]))
            prev = ("release", release, sv.pos[release].copy(), velocity, hand)
        else:
            sv.pos[frames] = sv.hold_ball(frames)
            sv.holder[frames] = 2
            sol.events.append((start, "hold", "both"))
            thrown = sv.throw((0, 1), start, end, sv.hold_ball)
            if thrown is not None:  # a two-hand shot: the fingers flick it out of the hold
                _, release, velocity = thrown
                sv.holder[release + 1:end + 1] = -2
                sv.pos[release + 1:end + 1] = np.nan
                sol.events.append((release, "shot", "both"))
                prev = ("shot", release, sv.pos[release].copy(), velocity, None)
                continue
            velocity = sv.release_velocity(end)
            if end < F - 1 and sv.p.height(sv.pos[end]) >= SHOT_HEIGHT and velocity[2] >= SHOT_RISE:
                sol.events.append((end, "shot", "both"))
                prev = ("shot", end, sv.pos[end].copy(), velocity, None)
            else:
                prev = ("hold_end", end, sv.pos[end].copy(), velocity, sv.keeper(end))
    _after_last(sv, prev)
    sol.unsolved = intervals(sv.holder == -2)
    return sol


def _after_last(sv: _Solver, prev) -> None:
    """The ball after the last possession: a shot's known flight, the last dribble's bounce back into
    a hand (a final catch, carried to the end) or free bounces, or a one-hand carry after a hold."""
    F, sol = sv.frames, sv.sol
    if prev is None or prev[1] >= F - 1:
        return
    kind, release, start_pos, velocity, hand = prev
    if kind == "shot":
        _shot_flight(sv, release, start_pos, velocity)
        return
    if kind == "release":
        found = sv.final_catch(release, start_pos, velocity, hand)
        if found is None and _one_hand_throw(sv, hand, sv.last_push, gather=True):
            return
        if found is None:
            sv.write_free_flight(release, start_pos, velocity, F - 1)
            return
        catch_hand, (catch, vz0, t1, v_xy, floor_z, _) = found
        sv.write_flight(release, catch, start_pos, vz0, t1, v_xy, floor_z)
        sol.events.append((catch, "catch", ("left", "right")[catch_hand]))
        frames = np.arange(catch, F)
        sv.pos[frames] = sv.hand_ball(catch_hand, frames)
        sv.holder[frames] = catch_hand
        return
    # After a hold that is not a shot: the hand that keeps the ball closest to where the hold left it.
    if hand is None:
        return
    sol.events.append((release + 1, "carry", ("left", "right")[hand]))
    if _one_hand_throw(sv, hand, release + 1):
        return
    frames = np.arange(release + 1, F)
    sv.pos[frames] = sv.hand_ball(hand, frames)
    sv.holder[frames] = hand


def _one_hand_throw(sv: _Solver, hand: int, start: int, gather: bool = False) -> bool:
    """The hand has the ball from `start` and throws it (a layup, a one-hand shot) before the clip
    ends: carry, throw and the shot's known flight written; False (nothing written) when no throw.
    With `gather` the dribble push at `start` was no push: the hand kept the ball."""
    track = lambda c: sv.hand_ball(hand, c)  # noqa: E731
    thrown = sv.throw((hand,), start, sv.frames - 1, track)
    if thrown is None:
        return False
    peak, release, velocity = thrown
    sol, name = sv.sol, ("left", "right")[hand]
    if gather:
        sol.events = [e for e in sol.events if not (e[1] == "release" and e[0] >= start)]
        sol.events.append((start, "carry", name))
    frames = np.arange(start, peak + 1)
    sv.pos[frames] = track(frames)
    sv.holder[start:release + 1] = hand
    sol.events.append((release, "shot", name))
    _shot_flight(sv, release, sv.pos[release].copy(), velocity)
    return True


def _shot_flight(sv: _Solver, release: int, start_pos, velocity) -> None:
    """A shot's known flight from its release: THROW_KNOWN_S (or less, when it falls back to its
    release height first); after that unsolved, said in a note."""
    F, sol = sv.frames, sv.sol
    if np.linalg.norm(velocity) > RELEASE_SPEED_MAX:
        sol.notes.append(f"shot at frame {release}: release speed {np.linalg.norm(velocity):.1f} m/s is not a "
                         "throw; its flight is left unsolved")
        return
    last = min(sv.shot_end(release, start_pos, velocity), release + max(int(THROW_KNOWN_S * sv.fps), 1))
    sv.write_free_flight(release, start_pos, velocity, last)
    if last < F - 1:
        sol.notes.append(f"frames {last + 1}-{F - 1}: the shot's flight is unknown: the hands show where it "
                         "leaves, not how fast (then a rim or board the clip does not show takes it)")
