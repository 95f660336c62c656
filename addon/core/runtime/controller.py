"""The run-time controller: a trained bundle drives characters frame by frame (numpy only).

`Controller(bundle, skeleton, characters=N, style=...)` keeps one `CharacterState` (batched over
the characters, lmp.md section 6): a 61-sample trajectory at 30 Hz (every 5th sample one of the
network's 13 keys), the past second of ball, contacts and phases, the phases of the keys now ..
+1 s, and the posture. `step(dt, controls)` runs one network frame per 1/30 s of `dt`, each the
stages in order, for all characters at once:

  controls (`channels`) -> heading and spin (`trajectory`, `spin`) -> target trajectory
  (`trajectory`) -> encode (`encode`) -> style noise (bounded, `styles`) -> network (`network`)
  -> decode (`decode`) -> pose (`pose`, with `foot_ik` and the steal's arm IK in `steal`) -> ball
  (`ball_physics`: physics unless a hand holds it) -> the holding hands onto the ball (`pose`)

and returns one `StepResult` per character (Clip conventions: Blender axes, metres, w x y z).
See docs/runtime.md for the conventions, the settings and the measured numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..bundle import Bundle, load_bundle
from ..control_mapping import TURN_RATE_MAX
from ..errors import CourtsideError
from ..features import FPS, FRAME_S
from ..labels import LABELS
from ..skeleton import Skeleton
from ..styles import Style, StyleNoise, bound_control, bound_noise, get_style
from . import ball_physics, decode, spin, steal, trajectory
from .channels import COLUMN, NEUTRAL_VALUES, control_values, safe_dt, safe_turn_delta, sanitise_controls, turn_delta
from .encode import CONTROL, KEY_SAMPLES, NOW, PAST_KEYS, Encoder, interpolate_keys
from .network import Runtime
from .pose import foot_ends, hands_to_ball, palms, pose
from .rig import Rig, skeleton_for_bundle
from .settings import ControllerSettings
from .state import CharacterState, SharedBall
from .vectors import smoothstep, unit, wrap, yaw_vec

START_SPACING_M = 1.5  # default start positions: this far apart along y
BALL_AHEAD_M, BALL_HEIGHT_M = 0.3, 0.5  # a starting owner without a ball in its row gets one here


@dataclass
class StepResult:
    """One character after a step (Clip conventions: Blender axes, metres, w x y z quaternions)."""

    rotations: np.ndarray  # (J, 4) local rotations
    root_translation: np.ndarray  # (3,) the root joint's translation (hips, world)
    positions: np.ndarray  # (J, 3) world joint positions (FK of the pose above)
    ball: np.ndarray  # (3,) ball centre
    ball_free: bool  # True: in flight / on the floor; False: under the character's control
    contacts: np.ndarray  # (5,) predicted contact values in CONTACT_BONES order, 0..1
    phases: np.ndarray  # (5, 2) current phase vectors, amplitude * (sin, cos)
    actions: np.ndarray  # (5,) predicted action values in LABELS order
    root: np.ndarray  # (3,) the root on the floor
    facing: np.ndarray  # (2,) unit facing direction
    trajectory: np.ndarray  # (13, 2) the trajectory keys on the floor (world xy), -1 s .. +1 s
    velocity: np.ndarray  # (2,) the root's current velocity on the floor (world)
    feet: np.ndarray  # (2, 3) left and right foot ends (toe tips), as the contact detector measures them
    frame: int  # network frames run so far
    has_ball: bool = False  # this character controls the ball (its own, or the shared one)
    owner: int | None = None  # who controls the ball: the shared ball's owner (None: free); alone: self or None
    recoveries: int = 0  # network frames after which this character's non-finite state was restored


def track_facing_lag(st, yaw_before: np.ndarray) -> None:
    """The facing lag after a frame in which the root turned from `yaw_before`: less the root's turn
    (each frame's is small, so its wrapped difference is the turn), kept equal modulo a whole turn
    to heading + spin - root yaw (a finished spin's offset drops by a whole turn)."""
    lag = st.facing_lag - wrap(st.root_yaw - yaw_before)
    st.facing_lag = lag + wrap(st.heading + st.spin_offset - st.root_yaw - lag)


class Controller:
    """N characters driven by one network (one batched forward pass per frame).

    bundle      a `Bundle` or the path of one
    skeleton    the character's `Skeleton` (or a Clip of it), with the bones the network was trained
                for, in the same order; default: `skeleton_for_bundle(bundle)`
    characters  how many characters share the network
    style       None (steady), a `Style`, a preset name or JSON object: character i then uses the
                style's seed + i; or a list of one style per character
    settings    `ControllerSettings`
    positions   (N, 2 or 3) start positions on the floor (default: 1.5 m apart along y)
    yaws        (N,) start facing angles (radians, counter-clockwise from +x)
    user_styles the user's style preset folder (the Blender side passes its extension user folder)
    inputs      raw network input rows (x (N, in), g (N, gating)) to start from instead of the
                training data's mean pose (the tests start from dataset rows)
    shared_ball True: the characters share one ball (default: `settings.shared_ball`); the character
                `owner` (default 0, None: a free ball) starts with it, the others defend and can steal
    """

    def __init__(self, bundle, skeleton: Skeleton | None = None, characters: int = 1, style=None,
                 settings: ControllerSettings | None = None, positions=None, yaws=None, user_styles=None,
                 inputs=None, shared_ball: bool | None = None, owner: int | None = 0):
        self.bundle = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
        self.layout = self.bundle.layout
        self.runtime = Runtime(self.bundle)
        self.encoder = Encoder(self.layout)
        self.settings = settings or ControllerSettings()
        self.shared_ball = bool(self.settings.shared_ball if shared_ball is None else shared_ball)
        if owner is not None and not 0 <= int(owner) < int(characters):
            raise ValueError(f"ball owner {owner} is not one of the {characters} characters")
        self._start_owner = None if owner is None else int(owner)
        skeleton = getattr(skeleton, "skeleton", skeleton)  # a Clip of the character will do
        self.skeleton = skeleton if skeleton is not None else skeleton_for_bundle(self.bundle)
        names, expected = self.skeleton.names, self.bundle.skeleton_names
        if expected and tuple(expected) != tuple(names):
            raise CourtsideError("the character's skeleton is not the one the network was trained for "
                                 f"({len(names)} bones against {len(expected)})", self.bundle.path)
        missing = [b for b in self.layout.posture_bones if b not in names]
        if missing:
            raise CourtsideError(f"the skeleton lacks the network's posture bones {', '.join(missing[:5])}",
                                 self.bundle.path)
        self.n = int(characters)
        if self.n < 1:
            raise ValueError("characters must be >= 1")
        self.roles = dict((self.bundle.metadata.get("skeleton") or {}).get("roles") or {})
        if not self.roles:
            from ..roles import detect_roles
            self.roles = detect_roles(self.skeleton)
        self.rig = Rig(self.skeleton, self.layout.posture_bones, self.roles)
        self.root_joint = self.rig.root_joint
        self.contact_count = len(self.layout.contact_bones)
        self._styles = self._make_styles(style, user_styles)
        # The control block's columns the controls command: the current and future keys' position,
        # direction, velocity and actions (a style may change them only within styles.CONTROL_BAND).
        commanded = np.zeros((len(KEY_SAMPLES), CONTROL.width), dtype=bool)
        for name in ("position", "direction", "velocity", "actions"):
            commanded[:, getattr(CONTROL, name)] = True
        self._commanded = commanded.ravel()
        self.reset(positions, yaws, inputs)

    def _make_styles(self, style, user_styles):
        if isinstance(style, (list, tuple)):
            if len(style) != self.n:
                raise ValueError(f"{len(style)} styles for {self.n} characters")
            styles = [get_style(s, user_styles) for s in style]
        else:
            base = get_style(style, user_styles)
            styles = [base.with_seed(base.seed + i) for i in range(self.n)]
        if any(not s.deterministic for s in styles) and not self.bundle.has_control_model:
            raise CourtsideError("this bundle has no control model, so styles with an amplitude need another "
                                 "network", self.bundle.path)
        return styles

    @property
    def styles(self) -> list[Style]:
        return list(self._styles)

    @property
    def owner(self) -> int | None:
        """The shared ball's owner (None: free, or no shared ball)."""
        return self.shared.owner if self.shared_ball else None

    @property
    def has_ball(self) -> np.ndarray:
        """(N,) bool: the character controls a ball (its own; with a shared ball: it is the owner)."""
        if self.shared_ball:
            return np.arange(self.n) == (-1 if self.shared.owner is None else self.shared.owner)
        return ~self.state.ball_free

    def reset(self, positions=None, yaws=None, inputs=None):
        """Put every character back at its start, from the bundle's start frame (a standing one-hand
        dribble of the training data; a bundle without one: the mean input row), or from network
        input rows `inputs` = (x (N, in), g (N, gating)), raw values; then run warm-up frames."""
        n, s = self.n, self.settings
        st = self.state = CharacterState.start(n, len(self.skeleton), len(self.rig.posture_index),
                                               self.contact_count, len(LABELS))
        if positions is not None:
            given = np.asarray(positions, dtype=float).reshape(n, -1)  # (N, 2) or (N, 3)
            st.root_pos[:, :min(given.shape[1], 3)] = given[:, :3]
        else:
            st.root_pos[:, 1] = START_SPACING_M * np.arange(n)
        st.root_pos[:, 2] = s.floor
        if yaws is not None:
            st.root_yaw = np.broadcast_to(np.asarray(yaws, dtype=float), (n,)).copy()
        if not (np.isfinite(st.root_pos).all() and np.isfinite(st.root_yaw).all()):
            raise CourtsideError("the characters' start positions and facings must be finite numbers")
        st.heading = st.root_yaw.copy()
        self.shared = SharedBall(self._start_owner if self.shared_ball else None)
        self.frame = 0
        self._accumulator = 0.0
        self.noise = [StyleNoise(style, self.bundle["control.latent_std"]) if self.bundle.has_control_model else None
                      for style in self._styles]
        if inputs is None:
            # the bundle's start frame (a standing one-hand dribble), else the mean input row
            start = (self.bundle["start.x"], self.bundle["start.g"]) if self.bundle.has_start else \
                (self.runtime.x_mean, self.runtime.g_mean)
            x = np.broadcast_to(start[0].astype(float), (n, self.layout.input_size)).copy()
            g = np.broadcast_to(start[1].astype(float), (n, self.layout.gating_size)).copy()
            x = self.encoder.neutral(x)
        else:
            x, g = (np.asarray(a, dtype=float).reshape(n, -1) for a in inputs)
        self.load_inputs(x, g)
        pose(st, self.rig, s)
        # Warm-up: the ball goes where the network puts it (the start pose has no hand on it yet), so
        # the take starts with the ball in the dribbling hand's rhythm; physics from the first step on.
        physics, s.free_ball_physics = s.free_ball_physics, False
        # ... and without a style: a styled warm-up can settle with the ball out of the hands, and the
        # take would start with it on the floor. The style fades in once the take starts.
        self._warming_up = True
        try:
            for _ in range(int(round(s.warmup_s * FPS))):
                self._tick(np.broadcast_to(NEUTRAL_VALUES, (n, len(NEUTRAL_VALUES))))
        finally:
            s.free_ball_physics = physics
            self._warming_up = False
        # The feet lock afresh where the settled pose puts them (not where the mean pose had them).
        self.state.locked[:] = False
        self.state.lock_weight[:] = 0.0
        self.state.plant_weight[:] = 0.0
        self.state.hip_drop[:] = 0.0
        self.frame = 0
        self._start_state = self._capture()
        if not np.isfinite(self._start_state[0]).all():
            raise CourtsideError("the network gives non-finite values from its start pose (a corrupt or "
                                 "overflowing network)", self.bundle.path)
        self.recoveries = np.zeros(n, dtype=int)  # network frames a character's state was restored after
        self._recovering = np.zeros(n, dtype=bool)
        self._last_finite = self._start_state

    def load_inputs(self, x: np.ndarray, g: np.ndarray):
        """Set the state from raw network input rows (N, in), (N, gating) at the current roots: the
        keys are taken as they are and the samples between keys interpolated."""
        st = self.state
        facing = yaw_vec(st.root_yaw)
        keys = self.encoder.read_inputs(x, g, facing, st.root_pos)
        st.traj = interpolate_keys(keys.control)
        st.traj[..., CONTROL.direction] = unit(st.traj[..., CONTROL.direction])
        st.posture = keys.posture
        st.ball_hist, st.ball_vel_hist = interpolate_keys(keys.ball_position), interpolate_keys(keys.ball_velocity)
        st.ball_pos, st.ball_vel = st.ball_hist[:, -1].copy(), st.ball_vel_hist[:, -1].copy()
        st.ball_free = ~keys.ball_known[:, -1]
        st.contact_hist = interpolate_keys(keys.contacts)
        st.contacts = keys.contacts[:, -1].copy()
        st.phase_hist = interpolate_keys(keys.phases[:, :PAST_KEYS + 1])
        st.phase_future = keys.phases[:, PAST_KEYS:].copy()
        st.actions = keys.control[:, PAST_KEYS, CONTROL.actions].copy()
        owner = self.shared.owner
        if self.shared_ball:  # one ball: the owner's (character 0's when none owns it), seen by everyone
            for a in (st.ball_hist, st.ball_vel_hist, st.ball_pos, st.ball_vel):
                a[:] = a[0 if owner is None else owner]
            st.ball_free[:] = owner is None
            if owner is not None and not keys.ball_known[owner, -1]:  # the owner's row has no ball: in front
                st.ball_pos[:] = st.root_pos[owner] + [0.0, 0.0, BALL_HEIGHT_M]
                st.ball_pos[:, :2] += BALL_AHEAD_M * facing[owner]
                st.ball_hist[:] = st.ball_pos[:, None]
                st.ball_vel[:], st.ball_vel_hist[:] = 0.0, 0.0

    def build_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, g) raw network inputs (N, in), (N, gating) of the current state."""
        return self.encoder.inputs(self.state)

    # ---- the step ----
    def step(self, dt: float, controls=None) -> list[StepResult]:
        """Advance by dt seconds (one network frame per 1/30 s; the remainder carries over) with the
        controls: one for every character or a list, one per character. Returns one result each.

        Bad numbers stop here: controls go through `sanitise_controls`, a non-finite turn_delta is
        ignored, a NaN or negative dt advances nothing and a longer one than MAX_STEP_S that much."""
        if isinstance(controls, (list, tuple)):
            if len(controls) != self.n:
                raise ValueError(f"{len(controls)} controls for {self.n} characters")
            values = np.stack([control_values(c) for c in controls])
            deltas = [turn_delta(c) for c in controls]
        else:
            values = np.broadcast_to(control_values(controls), (self.n, len(NEUTRAL_VALUES)))
            deltas = [turn_delta(controls)] * self.n
        values = sanitise_controls(values)  # whatever came in, the network sees values in range
        deltas = [safe_turn_delta(d) for d in deltas]
        dt = safe_dt(dt)
        # A turn given in radians for this step (a live pad) is spread over this step's frames, and
        # its rate drives the target trajectory; otherwise `turn` is a rate.
        st, given = self.state, np.array([d is not None for d in deltas])
        if given.any():
            st.pending_turn += np.array([d or 0.0 for d in deltas])
            rate = np.array([d or 0.0 for d in deltas]) / max(dt, 1e-6)
            turn_rate = max(self.settings.turn_rate, 1e-9)
            limit = 2.0 * max(1.0, TURN_RATE_MAX / turn_rate)  # twice the fastest a mapper asks for
            values[given, COLUMN["turn"]] = np.clip(rate[given] / turn_rate, -limit, limit)
        self._accumulator += dt
        ticks = int(math.floor(self._accumulator * FPS + 1e-6))
        self._accumulator -= ticks / FPS
        for k in range(ticks):
            st = self.state  # (recovery may put fresh arrays in)
            share = np.where(given, st.pending_turn / (ticks - k), np.nan)
            st.pending_turn = np.where(given, st.pending_turn - share, st.pending_turn)
            self._tick(values, share)
            self._recover()
        return self.results()

    def _tick(self, values: np.ndarray, heading_step=None):
        """One network frame: the stages in order."""
        st, s, rig = self.state, self.settings, self.rig
        yaw = st.root_yaw.copy()
        rate = trajectory.advance_heading(st, values, s, heading_step)
        spin.control(st, values[:, COLUMN["spin"]], s)
        st.facing_lag = st.facing_lag + st.heading_step + st.spin_step  # the command moved on
        has_ball = self.has_ball
        target_velocity = trajectory.blend_target(st, values, s, rate, has_ball)
        st.target_velocity = target_velocity
        spin.follow_travel(st, target_velocity, s)
        if self.shared_ball:
            steal.control(st, rig, s, values[:, COLUMN["steal"]], has_ball)
        spin.turn_root(st, rig, s, self.shared_ball, has_ball)
        x, g = self.encoder.inputs(st)
        x_norm, g_norm = self.runtime.normalise(x, g)
        self._apply_style(x_norm, target_velocity)
        self.advance(self.runtime.denormalise(self.runtime.forward(x_norm, g_norm)), values)
        track_facing_lag(self.state, yaw)
        self.frame += 1

    def advance(self, y: np.ndarray, values: np.ndarray | None = None):
        """The state one frame on from the raw (de-normalised) network outputs y (N, out)."""
        st = self.state
        out = self.encoder.outputs(y)
        facing = decode.advance(st, self.encoder, self.settings, out)
        pose(st, self.rig, self.settings)
        shoot = np.zeros(self.n) if values is None else np.asarray(values)[:, COLUMN["shoot"]]
        ball_physics.step_ball(st, self.rig, self.settings, out.ball, facing, shoot,
                               self.shared if self.shared_ball else None)
        hands_to_ball(st, self.rig, self.settings)
        st.palms_shown = self.palms()  # (where the next frame's ball stage finds the hands shown)

    def _apply_style(self, x_norm, target_velocity):
        """Style: the control block through the control autoencoder, its latent code moved by the
        style's seeded noise bounded to the usable band; the change that makes to the decoded block
        is added to the block, the commanded trajectory's part of it bounded (`styles.bound_control`;
        skipped for steady styles)."""
        active = [i for i, st in enumerate(self._styles) if not st.deterministic]
        if not active or self._warming_up:
            return
        fade = self.settings.style_fade_in_s  # (from the take's first frame: `frame` counts from 0 after the warm-up)
        weight = float(smoothstep((self.frame + 1) * FRAME_S / fade)) if fade > 0 else 1.0
        block = self.layout.input("control")
        z = self.runtime.encode(x_norm[active, block])
        follow = self._style_follow(active, target_velocity)
        eps = np.stack([self.noise[i].sample(FRAME_S) * self._styles[i].amplitude * weight * w
                        for i, w in zip(active, follow)])
        eps = bound_noise(eps, self.bundle["control.latent_std"])
        change = self.runtime.decode(z + eps.astype(np.float32)) - self.runtime.decode(z)
        x_norm[active, block] += bound_control(change, self._commanded).astype(x_norm.dtype)

    def _style_follow(self, active, target_velocity) -> np.ndarray:
        """How much of their styles' noise the `active` characters get this frame (`style_weight`):
        it falls at once to what the velocity error allows (the network's current velocity against
        the commanded one: all of it up to `style_velocity_error[0]`, none from `[1]` on) and comes
        back over `style_recover_s`. A style varies how the command is carried out, never whether."""
        st, s = self.state, self.settings
        error = np.linalg.norm(st.traj[active, NOW, CONTROL.velocity] - target_velocity[active], axis=-1)
        low, high = s.style_velocity_error
        allowed = np.clip((high - error) / max(high - low, 1e-6), 0.0, 1.0) if math.isfinite(high) else np.ones(len(active))
        rise = FRAME_S / s.style_recover_s if s.style_recover_s > 0 else 1.0
        st.style_weight[active] = np.minimum(allowed, st.style_weight[active] + rise)
        return st.style_weight[active]

    # ---- recovery from a non-finite state ----
    def _capture(self) -> tuple:
        return self.state.pack(), (self.shared.copy() if self.shared_ball else None)

    def _restore(self, snapshot: tuple, rows: np.ndarray) -> None:
        packed, ball = snapshot
        self.state.restore_rows(packed, rows)
        if ball is not None:
            self.shared = ball.copy()

    def _recover(self) -> None:
        """After a network frame: a character whose state holds NaN or inf (the network's output
        overflowed, or a caller wrote into the state) gets its last finite state back; when it goes
        non-finite again straight after, its start pose (as `reset` left it). Each is counted in
        `recoveries`. With a shared ball the characters share its state, so all of them go back."""
        snapshot = self._capture()
        bad = ~np.isfinite(snapshot[0]).all(axis=1)
        if bad.any():
            rows = np.arange(self.n) if self.shared_ball else np.flatnonzero(bad)
            again = rows[self._recovering[rows]]
            self._restore(self._last_finite, rows)
            if len(again):
                self._restore(self._start_state, again)
            self.recoveries[bad] += 1
            self._recovering[:] = False
            self._recovering[rows] = True
            snapshot = self._capture()
        else:
            self._recovering[:] = False
        self._last_finite = snapshot

    # ---- results ----
    def foot_ends(self) -> np.ndarray:
        """(N, 2, 3) left and right foot ends (toe tips) of the current pose."""
        return foot_ends(self.rig, self.state.g_rot, self.state.g_pos)

    def palms(self) -> np.ndarray:
        """(N, 2, 3) palm centres (left, right), as the contact detector measures them."""
        return palms(self.rig, self.state.g_rot, self.state.g_pos)

    def results(self) -> list[StepResult]:
        st = self.state
        facing = yaw_vec(st.root_yaw)
        feet = self.foot_ends()
        has_ball = self.has_ball
        return [StepResult(
            rotations=st.local_rot[i].copy(), root_translation=st.root_translation[i].copy(),
            positions=st.g_pos[i].copy(), ball=st.ball_pos[i].copy(), ball_free=bool(st.ball_free[i]),
            contacts=st.contacts[i].copy(), phases=st.phase_future[i, 0].copy(), actions=st.actions[i].copy(),
            root=st.root_pos[i].copy(), facing=facing[i].copy(),
            trajectory=st.traj[i, KEY_SAMPLES, CONTROL.position].copy(),
            velocity=st.traj[i, NOW, CONTROL.velocity].copy(), feet=feet[i], frame=self.frame,
            has_ball=bool(has_ball[i]), owner=self.owner if self.shared_ball else (i if has_ball[i] else None),
            recoveries=int(self.recoveries[i])) for i in range(self.n)]
