"""Ball reconstruction for mocap without a ball (all public basketball mocap, CMU included).

The hands tell where the ball must have been: a dribbling hand pushes down and lets go when it
starts to brake (its downward speed peaks), the ball falls, bounces off the floor with restitution
and meets a hand again; two palms close together hold it; a hold that rises above the head ends in
a shot. The solver turns those events into a physically consistent track:

- possession: the ball centre sits one radius under the palm (one hand) or between the palms
  (hold), so the hand-ball distance is 0 there;
- flight between a release and the next catch: a gravity parabola down to a floor bounce and a
  parabola up, solved exactly through both end points; the catch frame is chosen among candidate
  frames to best match the hand's velocity at release and at the catch (no impulse from nowhere);
- after the last release (or a shot): free ballistic flight with bounces until the clip ends.
Frames no event explains are left NaN and reported as unsolved ranges, never faked.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ball import BALL_RADIUS_M
from .contacts import BodyPoints, intervals

GRAVITY = 9.81
FLIGHT_MIN_S = 0.2  # shortest dribble flight (release to catch)
FLIGHT_MAX_S = 1.5
CONTACT_MIN_S = 0.06  # shortest time a hand keeps the ball before pushing again
RELEASE_SPEED_MIN = 0.5  # m/s downward palm speed that counts as a dribble push
DRIBBLE_HEIGHT_MAX = 1.35  # m above the floor: higher hands do not dribble
ACTIVITY_MIN = 0.25  # m/s RMS vertical palm speed over +-0.4 s for a dribbling hand
ACTIVITY_RATIO_MIN = 1.4  # ... and clearly more than the other hand (running pumps both arms alike)
HOLD_SPACING = 2 * BALL_RADIUS_M + 0.04  # palms closer than this hold the ball (2 cm each side)
HOLD_MIN_S = 0.15
SHOT_HEIGHT = 1.4  # m above the floor: a hold this high ends in a shot
SHOT_ANGLE_DEG = 52.0
SHOT_TARGET = (4.6, 3.05)  # a free throw: rim 4.6 m ahead, 3.05 m up
RELEASE_SPEED_MAX = 12.0


@dataclass
class BallSettings:
    radius: float = BALL_RADIUS_M
    restitution: float = 0.85  # a regulation ball dropped from 1.8 m bounces to 1.2-1.4 m
    gravity: float = GRAVITY


@dataclass
class BallSolution:
    positions: np.ndarray  # (F, 3), NaN where unsolved
    holder: np.ndarray  # (F,) 0 left hand, 1 right hand, 2 both, -1 flight, -2 unsolved
    events: list = field(default_factory=list)  # (frame, kind, hand) kinds: catch, release, shot, hold
    flights: list = field(default_factory=list)  # (release frame, end frame, bounce frames...) per flight
    unsolved: list = field(default_factory=list)  # [start, end] inclusive frame ranges
    notes: list = field(default_factory=list)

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


def _facing(points: BodyPoints) -> np.ndarray:
    """(F, 2) horizontal facing unit vectors from the hands' midline around the hips (coarse)."""
    lateral = points.palms[:, 0] - points.palms[:, 1]
    forward = np.stack([lateral[:, 1], -lateral[:, 0]], axis=-1)  # lateral x up, left is +lateral
    return forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)


class _Solver:
    def __init__(self, points: BodyPoints, fps: float, settings: BallSettings):
        self.p = points
        self.fps = fps
        self.s = settings
        self.frames = len(points.palms)
        self.pos = np.full((self.frames, 3), np.nan)
        self.holder = np.full(self.frames, -2, dtype=np.int64)
        self.sol = BallSolution(self.pos, self.holder)
        sigma = 0.02 * fps
        self.vel = _smooth(points.palm_velocity, sigma)  # (F, 2, 3)
        self.height = points.height(points.palms)  # (F, 2)

    # ---- where the ball is while a hand (or both) has it ----
    def hand_ball(self, hand: int, frames) -> np.ndarray:
        return self.p.palms[frames, hand] - np.array([0.0, 0.0, self.s.radius])

    def hold_ball(self, frames) -> np.ndarray:
        left, right = self.p.palms[frames, 0], self.p.palms[frames, 1]
        mid = 0.5 * (left + right)
        half = 0.5 * np.linalg.norm(left - right, axis=-1)
        push = np.sqrt(np.maximum(self.s.radius ** 2 - half ** 2, 0.0))  # palms inside the ball: move it out
        # Forward, made perpendicular to the palm line, so the ball touches both palms.
        line = (left - right) / np.maximum(2 * half[..., None], 1e-9)
        facing = _facing(self.p)[frames]
        forward = np.concatenate([facing, np.zeros_like(half)[..., None]], axis=-1)
        forward -= np.sum(forward * line, axis=-1, keepdims=True) * line
        forward /= np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)
        return mid + forward * push[..., None]

    # ---- event detection ----
    def holds(self) -> list[list[int]]:
        spacing = np.linalg.norm(self.p.palms[:, 0] - self.p.palms[:, 1], axis=-1)
        runs = intervals(spacing < HOLD_SPACING)
        return [r for r in runs if (r[1] - r[0] + 1) >= HOLD_MIN_S * self.fps]

    def dribble_releases(self, hold_mask: np.ndarray) -> list[tuple[int, int]]:
        vz = self.vel[..., 2]
        half = int(0.4 * self.fps)
        activity = np.sqrt(_smooth(vz ** 2, half / 2))  # (F, 2)
        active = np.argmax(activity, axis=1)
        releases = []
        for hand in (0, 1):
            for f in _local_minima(vz[:, hand]):
                dominant = activity[f, hand] >= ACTIVITY_RATIO_MIN * activity[f, 1 - hand]
                if (active[f] == hand and dominant and activity[f, hand] >= ACTIVITY_MIN
                        and vz[f, hand] <= -RELEASE_SPEED_MIN
                        and self.height[f, hand] <= DRIBBLE_HEIGHT_MAX and not hold_mask[f]):
                    releases.append((int(f), hand))
        releases.sort()
        kept = []  # one push per stroke: of pushes closer than the shortest cycle keep the stronger
        for f, hand in releases:
            if kept and f - kept[-1][0] < (FLIGHT_MIN_S + CONTACT_MIN_S) * self.fps:
                if vz[f, hand] < vz[kept[-1][0], kept[-1][1]]:
                    kept[-1] = (f, hand)
                continue
            kept.append((f, hand))
        return kept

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
        v_xy = (targets[:, :2] - start_pos[:2]) / T[:, None]
        hand_catch = target_vel_fn(cands)
        cost = (np.abs(vz0 - start_vel_hand[2]) + 0.5 * np.linalg.norm(v_xy - start_vel_hand[:2], axis=-1)
                + 0.5 * np.abs(vz_catch - hand_catch[:, 2]))
        cost = np.where(ok & (np.abs(vz0) <= RELEASE_SPEED_MAX), cost, np.inf)
        best = int(np.argmin(cost))
        if not np.isfinite(cost[best]):
            return None
        return int(cands[best]), float(vz0[best]), float(t1[best]), v_xy[best], float(floor_z[best])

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
        self.pos[frames, :2] = start_pos[:2] + v_xy * tau[:, None]
        self.pos[frames, 2] = z
        self.clamp_to_floor(frames)
        self.holder[frames] = -1
        self.sol.flights.append((release, catch, release + t1 * self.fps))

    def write_free_flight(self, release: int, start_pos, velocity, end: int):
        """Ballistic flight with bounces (horizontal speed kept) from `release` to frame `end`."""
        g, e = self.s.gravity, self.s.restitution
        frames = np.arange(release + 1, end + 1)
        if len(frames) == 0:
            return
        z0, vz, t0 = start_pos[2], float(velocity[2]), 0.0
        times = (frames - release) / self.fps
        xy = start_pos[:2] + np.asarray(velocity[:2]) * times[:, None]
        z = np.empty_like(times)
        bounces = []
        remaining = np.ones(len(times), dtype=bool)
        while remaining.any():
            # The floor under where this arc comes down (one refinement is plenty for a floor tilt).
            floor_z = self.p.floor_at(start_pos[:2] + np.asarray(velocity[:2]) * t0) + self.s.radius
            a = z0 - floor_z
            disc = vz ** 2 + 2 * g * max(a, 0.0)
            t_hit = (vz + np.sqrt(disc)) / g  # time to reach the floor from this segment's start
            seg = remaining & (times - t0 <= t_hit)
            tt = times[seg] - t0
            z[seg] = z0 + vz * tt - g * tt ** 2 / 2
            remaining &= ~seg
            v_hit = vz - g * t_hit
            t0 += t_hit
            z0, vz = floor_z, -e * v_hit
            bounces.append(release + t0 * self.fps)
            if vz < 0.3:  # too slow to bounce again: it rolls
                z[remaining] = -np.inf  # rolling: clamped onto the floor below
                break
        self.pos[frames, :2] = xy
        self.pos[frames, 2] = z
        self.clamp_to_floor(frames)
        self.holder[frames] = -1
        self.sol.flights.append((release, end + 1, *bounces[:-1]))

    def shot_velocity(self, frame: int, start_pos) -> np.ndarray:
        """A set shot towards a rim ahead of the facing direction (SHOT_TARGET), at SHOT_ANGLE_DEG."""
        g = self.s.gravity
        theta = np.radians(SHOT_ANGLE_DEG)
        d, rim = SHOT_TARGET
        rise = rim - float(self.p.height(np.asarray(start_pos)))
        denom = 2 * np.cos(theta) ** 2 * (d * np.tan(theta) - rise)
        speed = np.sqrt(g * d ** 2 / denom) if denom > 0 else 7.0
        facing = _facing(self.p)[frame]
        return np.array([*(facing * speed * np.cos(theta)), speed * np.sin(theta)])


def solve_ball(points: BodyPoints, fps: float, settings: BallSettings = BallSettings()) -> BallSolution:
    sv = _Solver(points, fps, settings)
    sol = sv.sol
    F = sv.frames
    hold_runs = sv.holds()
    hold_mask = np.zeros(F, dtype=bool)
    for s, e in hold_runs:
        hold_mask[s:e + 1] = True
    # Possessions in time order: ("hand", start_hint, release frame, hand) or ("hold", start, end, shot).
    possessions = [("hand", None, f, h) for f, h in sv.dribble_releases(hold_mask)]
    for s, e in hold_runs:
        shot = bool((sv.height[s:e + 1].max(axis=1) >= SHOT_HEIGHT).any())
        possessions.append(("hold", s, e, shot))
    possessions.sort(key=lambda p: p[2])

    prev = None  # (kind, release frame, release pos, hand velocity) of the last possession
    contact_min = max(int(CONTACT_MIN_S * fps), 1)
    for kind, start_hint, end, extra in possessions:
        if prev is not None and prev[0] == "shot":
            sol.notes.append(f"frames {end}: hand motion after the shot at frame {prev[1]} has no ball to hold")
            continue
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
            start = 0 if kind == "hand" else start_hint
            if start > 0:
                sol.unsolved.append([0, start - 1])
        elif prev[0] == "hold_end":  # handed over directly from a hold
            start = prev[1] + 1
        else:
            release = prev[1]
            lo = max(release + int(FLIGHT_MIN_S * fps), window[0] if window[0] is not None else 0)
            hi = min(release + int(FLIGHT_MAX_S * fps), window[1])
            found = sv.solve_flight(release, prev[2], prev[3], np.arange(lo, hi + 1), target, target_vel)
            if found is None:
                sol.unsolved.append([release + 1, end])
                prev = None
                continue
            start, vz0, t1, v_xy, floor_z = found
            sv.write_flight(release, start, prev[2], vz0, t1, v_xy, floor_z)
            sol.events.append((start, "catch", "both" if kind == "hold" else ("left", "right")[extra]))
        frames = np.arange(start, end + 1)
        if kind == "hand":
            sv.pos[frames] = sv.hand_ball(hand, frames)
            sv.holder[frames] = hand
            sol.events.append((end, "release", ("left", "right")[hand]))
            prev = ("release", end, sv.pos[end].copy(), sv.vel[end, hand])
        else:
            sv.pos[frames] = sv.hold_ball(frames)
            sv.holder[frames] = 2
            sol.events.append((start, "hold", "both"))
            if extra:
                sol.events.append((end, "shot", "both"))
                prev = ("shot", end, sv.pos[end].copy(), None)
            else:
                prev = ("hold_end", end, sv.pos[end].copy(), sv.vel[end].mean(axis=0))
    # After the last possession.
    if prev is None:
        if not sol.events:
            sol.unsolved = [[0, F - 1]]
    elif prev[0] == "shot":
        sv.write_free_flight(prev[1], prev[2], sv.shot_velocity(prev[1], prev[2]), F - 1)
    elif prev[0] == "release":
        sv.write_free_flight(prev[1], prev[2], prev[3], F - 1)
    elif prev[1] < F - 1:
        sol.unsolved.append([prev[1] + 1, F - 1])
    sol.unsolved = intervals(sv.holder == -2)
    return sol
