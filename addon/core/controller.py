"""The run-time controller: a trained bundle drives characters frame by frame (numpy only).

`Controller(bundle, skeleton, characters=N, style=...)` keeps, per character, what the reference
runtime keeps (lmp.md section 6): a 61-sample trajectory at 30 Hz (30 past samples, the current one
and 30 future ones; every 5th sample is one of the network's 13 keys), the past 30 samples of the
ball, the contacts and the local phases, the phases of the 7 keys now..+1 s, and the posture.
`step(dt, controls)` runs one network frame per 1/30 s of `dt` and returns one `StepResult` per
character: the pose as local rotations (J, 4) + root translation (Clip conventions: Blender axes,
metres, quaternions w x y z), the ball, the contacts, the phases and the actions.

One network frame, for all characters at once:
 1. The controls become a target trajectory (travel velocity in the heading frame, facing with turn
    and spin, actions, dribble pivot), blended into the predicted future samples PFNN-style:
    positions through their per-sample deltas, weights 1 - (1 - tau)^bias growing from now to +1 s.
    A spin turns the character itself: rigidly (root, posture, foot locks, held ball, past facings)
    about its planted foot when standing or its root when moving, the travel velocity held in the
    world, the network's own root motion blended back in when the spin is done.
 2. The inputs are built from the buffers exactly as `training/dataset.py: variant_features` builds
    a row from mocap (`core.motion_features` conventions: root frame x forward, y left, z up; keys
    at -30 .. +30 frames; ball keys -30 .. 0 with w = clamp(1 - distance / 1.25 m)), normalised.
 3. Style: the control block goes through the control autoencoder, `amplitude * eps` is added to
    its latent code (eps ~ N(0, latent_std), seeded per character), and the decoded block replaces
    it (skipped at amplitude 0).
 4. One batched forward pass (gating + blended experts, `Runtime`), de-normalised outputs.
 5. Root: (dx, dy, dyaw) of the frame, faded to 0 with the predicted Stand value, integrated.
    The trajectory moves on one sample; its future is the predicted 6 keys (interpolated).
 6. Phases: `features.advance_phases` on the 7 keys now..+1 s with the predicted update / state.
 7. Posture: positions are the 50/50 blend of the prediction and previous + velocity / 30.
    Rotations from the predicted forward / up axes; bones outside the posture set keep their
    local rotation; locals by inverse FK.
 8. Feet: a predicted contact (threshold 0.5) locks the foot end (toe tip) where it is shown; a
    two-bone IK (`core.ik`) bends the leg to hold it there, and lets go as the toe lifts.
 9. Ball: the network's ball (w * position / w) while controlled, pulled onto the floor by the
    predicted ball-floor contact; a shot releases it into a ballistic flight with floor bounces; a
    catch (hand contact predicted near the ball) hands it back. Never below the floor
    (z >= radius) and never inside the torso (a capsule from the hips to the neck).
    With `shared_ball` the characters share one ball and an owner: the others see it where it is,
    and a defender's steal guides its nearer hand to the ball (arm two-bone IK) and takes it.
See docs/runtime.md for the conventions, the settings and the measured numbers.
"""
from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import quat
from .ball import BALL_RADIUS_M
from .ballsolve import GRAVITY, SHOT_ANGLE_DEG, SHOT_TARGET
from .bundle import Bundle, load_bundle
from .errors import CourtsideError
from .features import (BALL_CONTROL_RADIUS, BALL_KEYS, CONTROL_PER_KEY, FPS, FUTURE_KEYS, KEY_STEP, KEYS,
                       OPPONENT_RADIUS, PAST_KEYS, PHASE_KEYS, advance_phases)
from .control_curves import CHANNELS
from .control_mapping import TURN_RATE_MAX
from .ik import apply_two_bone, matrix as _matrix, length as _norm, two_bone_ik
from .labels import LABELS
from .names import safe_component
from .skeleton import Skeleton
from .styles import Style, StyleNoise, get_style

PAST = PAST_KEYS * KEY_STEP  # 30 past samples
NOW = PAST  # index of the current sample
SAMPLES = 2 * PAST + 1  # 61 trajectory samples at 30 Hz
KEY_SAMPLES = np.arange(0, SAMPLES, KEY_STEP)  # the 13 keys
BALL_SAMPLES = KEY_SAMPLES[:BALL_KEYS]  # the 7 ball / contact keys, -1 s .. now
DT = 1.0 / FPS
STAND, MOVE, DRIBBLE, HOLD, SHOOT = range(len(LABELS))
ACTIONS = slice(12, 17)  # inside a 17-value control row
_PLANAR = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [9, 10]])  # its 2-d vectors (position, facing, velocity,
# dribble pivot, momentum): what a change of root frame turns
ROOT_ACTIONS = slice(11, 16)  # inside the 16-value root output
_ROOT_PLANAR = np.array([[3, 4], [5, 6], [8, 9]])  # its 2-d vectors: velocity, dribble pivot, momentum
HAND_OFFSET = 0.1  # palm centre along the hand bone (contacts.ContactSettings.hand_offset)
FAR = 1.0e3  # where an unknown ball is put (its weight is 0 there)


# -- controls ---------------------------------------------------------------------------------------

# The canonical control channels (the keys of `core.control_curves`), in this order.
CONTROL_CHANNELS = ("move_x", "move_y", "turn", "sprint", "spin", "dribble_x", "dribble_y", "dribble_height",
                    "dribble_frequency", "hold", "shoot", "steal")
_NEUTRAL = np.array([0, 0, 0, 0, 0, 0, 0, 0.5, 0.5, 0, 0, 0], dtype=float)
_PAIRS = {"move": ("move_x", "move_y"), "interaction": ("dribble_x", "dribble_y"),
          "dribble": ("dribble_x", "dribble_y")}


def turn_delta(controls):
    """The heading turn of this step in radians when the controls carry one (`Controls.turn_delta`,
    what a live pad's stick roll gives), else None (the turn rate `turn` is used)."""
    if controls is None or isinstance(controls, np.ndarray):
        return None
    value = controls.get("turn_delta") if isinstance(controls, dict) else getattr(controls, "turn_delta", None)
    return None if value is None else float(value)


def control_values(controls) -> np.ndarray:
    """(12,) values in CONTROL_CHANNELS order from controls of any of these forms:

    None (neutral); a dict of channel names (as `ControlCurves.sample` gives); an object with
    those attributes, such as `core.control_mapping.Controls`; or an object with pairs `move` and
    `interaction` (or `dribble`) and the scalars. Booleans count as 0 / 1. `turn` is a fraction of
    `ControllerSettings.turn_rate` (2 pi rad/s, `control_mapping.TURN_RATE_MAX`).
    """
    out = _NEUTRAL.copy()
    if controls is None:
        return out
    if isinstance(controls, np.ndarray):
        return np.asarray(controls, dtype=float).reshape(len(CONTROL_CHANNELS))
    get = controls.get if isinstance(controls, dict) else (lambda k, d=None: getattr(controls, k, d))
    for pair, (a, b) in _PAIRS.items():
        value = get(pair, None)
        if value is not None and not isinstance(value, (int, float)):
            out[CONTROL_CHANNELS.index(a)], out[CONTROL_CHANNELS.index(b)] = float(value[0]), float(value[1])
    for k, name in enumerate(CONTROL_CHANNELS):
        value = get(name, None)
        if value is not None:
            out[k] = float(value)
    return out


# Every channel's range (`core.control_curves.CHANNELS`), in CONTROL_CHANNELS order.
_LOW = np.array([CHANNELS[name][0] for name in CONTROL_CHANNELS])
_HIGH = np.array([CHANNELS[name][1] for name in CONTROL_CHANNELS])
MAX_TURN_DELTA = math.pi  # rad in one step (a pad's mapper gives at most 2 pi rad/s x dt)
MAX_STEP_S = 1.0  # one `step` advances at most 30 frames: a stalled caller does not spiral (nor 1e308 hang)


def sanitise_controls(values: np.ndarray) -> np.ndarray:
    """(N, 12) control values made safe for the network: NaN is the channel's neutral value, and
    every value is clamped to its channel's range (so +-inf and 1e308 are full scale). Values that
    are in range come back unchanged, bit for bit."""
    v = np.asarray(values, dtype=float)
    return np.where(np.isnan(v), _NEUTRAL, np.clip(v, _LOW, _HIGH))


def _safe_turn_delta(delta):
    """A per-step turn as given, clamped to a half turn; a non-finite one is ignored (None: the
    turn rate channel is used)."""
    if delta is None or not math.isfinite(delta):
        return None
    return min(max(delta, -MAX_TURN_DELTA), MAX_TURN_DELTA)


def _safe_dt(dt) -> float:
    dt = float(dt)
    return min(dt, MAX_STEP_S) if math.isfinite(dt) and dt > 0.0 else 0.0


# The per-character state (each array's first axis is the character): what `Controller` checks for
# non-finite values after every network frame and restores row by row when it finds one.
_STATE = ("root_pos", "root_yaw", "heading", "spin_offset", "spin_goal", "spin_speed", "spin_weight",
          "spin_velocity", "pivot_side", "_spin_step", "_heading_step", "_pivot_weight", "steal_weight",
          "steal_side", "steal_block", "pending_turn", "traj", "ball_hist", "ball_vel_hist", "contact_hist",
          "phase_hist", "phase_future", "posture", "local_rot", "ball_free", "ball_pos", "ball_vel",
          "since_release", "shoot_time", "contacts", "actions", "lock_pos", "lock_weight", "locked",
          "unlocked_s", "root_translation", "g_rot", "g_pos")
_SHARED_STATE = ("owner", "_handover_left", "_handover_offset")  # one shared ball's: not per character


# -- the numpy network ------------------------------------------------------------------------------

class Runtime:
    """The bundle's network as numpy matrices laid out for a batch of characters.

    Each motion layer keeps its K experts side by side, each with its bias as one more input
    column: W_cat = [W_1^T b_1 | .. | W_K^T b_K], shape (out, K * (in + 1)). A frame builds, per
    character n, the Khatri-Rao vector z_n = w_n (x) [h_n, 1] = [w_n1 h_n, w_n1, .., w_nK h_n, w_nK]
    (the gating weights times the layer input and a 1) and runs one matrix product per layer for the
    whole batch, y_n = sum_k w_nk (W_k^T h_n + b_k) = W_cat z_n: the same maths as
    `core.network.forward` and torch's `ExpertLinear`, exactly (no approximation), with the expert
    mixing and the bias inside the product. One character is one matrix-vector product per layer
    (all the expert weights read once: memory-bound); B characters one (out, K*(in+1)) x
    (K*(in+1), B) product, which reads the weights once however many characters there are.

    `forward` reuses buffers kept per batch size (one Runtime per thread); what it returns is new.
    """

    def __init__(self, bundle: Bundle):
        self.bundle = bundle
        # Gating layers with the bias as a last input row: [h, 1] @ [[W], [b]].
        self.gating = [np.ascontiguousarray(np.vstack([w, b[None]]), dtype=np.float32)
                       for w, b in bundle.layers("gating")]
        layers = bundle.layers("motion")
        self.experts = int(layers[0][0].shape[0])
        # (K, in, out), (K, out) -> (out, K * (in + 1)): row o = [W_1[:, o], b_1[o], .., W_K[:, o], b_K[o]].
        self.motion = [np.ascontiguousarray(np.concatenate([np.asarray(w), np.asarray(b)[:, None, :]], axis=1)
                                            .transpose(2, 0, 1).reshape(w.shape[2], -1), dtype=np.float32)
                       for w, b in layers]
        self.sizes = [int(w.shape[1]) for w, _ in layers]  # each layer's input size
        n = bundle.weights
        self.x_mean, self.x_std = n["norm.x_mean"].astype(np.float32), n["norm.x_std"].astype(np.float32)
        self.g_mean, self.g_std = n["norm.g_mean"].astype(np.float32), n["norm.g_std"].astype(np.float32)
        self.y_mean, self.y_std = n["norm.y_mean"].astype(np.float64), n["norm.y_std"].astype(np.float64)
        self.encoder = [(w.astype(np.float32), b.astype(np.float32)) for w, b in bundle.layers("control.encoder")]
        self.decoder = [(w.astype(np.float32), b.astype(np.float32)) for w, b in bundle.layers("control.decoder")]
        self._work = {}  # batch size -> _Workspace

    @property
    def weight_bytes(self) -> int:
        """Bytes of motion-network weights one frame reads (the experts and biases of every layer)."""
        return sum(w.nbytes for w in self.motion)

    @property
    def flops_per_row(self) -> int:
        """Multiply-adds x 2 of the motion network for one character (all experts run)."""
        return 2 * sum(w.shape[0] * w.shape[1] for w in self.motion)

    def _workspace(self, rows: int) -> "_Workspace":
        work = self._work.get(rows)
        if work is None:
            work = _Workspace(self, rows)
            if rows <= 64:  # kept for the batch sizes of a live scene; big offline batches are not
                if len(self._work) >= 8:  # a few sizes at most (characters added / removed)
                    self._work.clear()
                self._work[rows] = work
        return work

    def _gate(self, g_norm, work: "_Workspace") -> np.ndarray:
        """(B, gating) -> (B, K) softmax weights, in the workspace's buffer."""
        h = work.gating_in
        h[:, :-1] = g_norm
        last = len(self.gating) - 1
        for i, w in enumerate(self.gating):
            out, scratch = work.gating_out[i]
            if i < last:
                np.matmul(h, w, out=out[:, :-1])
                _elu_into(out[:, :-1], out[:, :-1], scratch)
            else:
                # softmax with the ufuncs' own reductions into buffers: after a frame's products
                # (cold caches) they cost a third of ndarray.max / .sum (11 and 7 against 18 and 15 us)
                np.matmul(h, w, out=out)
                np.maximum.reduce(out, axis=1, keepdims=True, out=work.row)
                np.subtract(out, work.row, out=out)
                np.exp(out, out=out)
                np.add.reduce(out, axis=1, keepdims=True, out=work.row)
                np.divide(out, work.row, out=out)
            h = out
        return h

    def expert_weights(self, g_norm: np.ndarray) -> np.ndarray:
        """(B, gating) normalised -> (B, K) softmax expert weights, float32."""
        g_norm = np.asarray(g_norm, dtype=np.float32)
        return self._gate(g_norm, self._workspace(len(g_norm))).copy()

    def forward(self, x_norm: np.ndarray, g_norm: np.ndarray) -> np.ndarray:
        """(B, inputs), (B, gating) normalised -> (B, outputs) normalised, float32."""
        rows = len(x_norm)
        work = self._workspace(rows)
        weights = self._gate(g_norm, work)  # (B, K)
        h = work.inputs[0]
        h[:, :-1] = x_norm  # [x, 1]
        last = len(self.motion) - 1
        for i, w in enumerate(self.motion):
            z = work.z[i]
            # z_n = w_n (x) [h_n, 1]: einsum's outer-product loop (faster here than a broadcasting multiply)
            np.einsum("nk,ni->nki", weights, h, out=z[:rows].reshape(rows, self.experts, h.shape[1]))
            y = work.y[i]
            if rows == 1:  # a matrix-vector product: OpenBLAS's GEMV (memory-bound)
                np.matmul(w, z[0], out=y[:, 0])
            else:
                np.matmul(w, z.T, out=y)  # (out, cols)
            y = y[:, :rows].T  # (B, out) view
            if i == last:
                return np.array(y, dtype=np.float32, order="C")
            h = work.inputs[i + 1]
            _elu_into(y, h[:, :-1], work.scratch[i])  # [elu(y), 1], contiguous for the next einsum

    def normalise(self, x: np.ndarray, g: np.ndarray):
        return ((x - self.x_mean) / self.x_std).astype(np.float32), ((g - self.g_mean) / self.g_std).astype(np.float32)

    def denormalise(self, y_norm: np.ndarray) -> np.ndarray:
        return y_norm * self.y_std + self.y_mean

    def encode(self, c: np.ndarray) -> np.ndarray:
        return _relu_mlp(self.encoder, c)

    def decode(self, z: np.ndarray) -> np.ndarray:
        return _relu_mlp(self.decoder, z)


class _Workspace:
    """`Runtime.forward`'s buffers for one batch size, so a frame allocates only its result."""

    def __init__(self, runtime: Runtime, rows: int):
        def ones_column(size):  # (rows, size + 1) with a last column of ones (the bias input)
            a = np.empty((rows, size + 1), np.float32)
            a[:, -1] = 1.0
            return a

        self.gating_in = ones_column(runtime.gating[0].shape[0] - 1)
        self.row = np.empty((rows, 1), np.float32)
        last = len(runtime.gating) - 1
        self.gating_out = [(ones_column(w.shape[1]) if i < last else np.empty((rows, w.shape[1]), np.float32),
                            np.empty((rows, w.shape[1]), np.float32)) for i, w in enumerate(runtime.gating)]
        cols = _padded_batch(rows)
        self.inputs = [ones_column(size) for size in runtime.sizes]  # [h, 1] per layer
        # The padding rows of z stay zero (only the first `rows` are written), so the padding
        # columns of every product are zero and are never read.
        self.z = [np.zeros((cols, w.shape[1]), np.float32) for w in runtime.motion]
        self.y = [np.empty((w.shape[0], cols), np.float32) for w in runtime.motion]
        self.scratch = [np.empty((rows, w.shape[0]), np.float32) for w in runtime.motion[:-1]]


def _padded_batch(rows: int) -> int:
    """Columns of the batched product for `rows` characters: OpenBLAS's SkylakeX sgemm runs the
    small dimension in register blocks, and a partial block costs about as much as a full one
    (paper-size layer 0, 2 cores: 8 columns 0.49 ms, 10: 0.72, 16: 0.66, 24: 0.90; all three
    layers, 10 characters 1.79 ms, padded to 16 1.70), so batches of 3 to 24 are padded to 4, 8, 16
    or 24 with zero columns; above 24 padding stopped paying (28 -> 32: 2.7 -> 3.3 ms)."""
    if rows <= 2 or rows > 24:
        return rows
    return next(c for c in (4, 8, 16, 24) if c >= rows)


def _elu_into(x, out, scratch):
    """out = ELU(x) = max(x, expm1(min(x, 0))): bit for bit np.where(x > 0, x, expm1(x)) (checked
    for every negative float32; expm1(x) >= x), in three passes; out and scratch are x's shape
    (out may be x)."""
    np.minimum(x, 0, out=scratch)
    np.expm1(scratch, out=scratch)
    return np.maximum(x, scratch, out=out)


def _relu_mlp(layers, h):
    h = np.asarray(h, dtype=np.float32)
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0)
    return h


# -- settings and results ---------------------------------------------------------------------------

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
    foot_ik: bool = True
    contact_threshold: float = 0.5
    ball_contact_threshold: float = 0.1  # ball-floor contact: the ball is snapped to the floor smoothly up to this
    # Letting go: the lock follows the network's toe back as the toe lifts (fully by lock_lift_m above
    # where it was locked), at most over lock_blend_out_s, and after lock_hold_s whatever the height.
    lock_blend_out_s: float = 0.2
    lock_lift_m: float = 0.05
    lock_hold_s: float = 0.4
    max_leg_extension: float = 0.975  # of the leg's length (the network's own legs: 99 % below 0.975)
    # A lock never holds the toe farther than this (on the floor) from where the network puts it: a
    # contact predicted on for too long otherwise drags a leg far behind a moving body.
    lock_max_offset_m: float = 0.12
    ball_radius: float = BALL_RADIUS_M
    restitution: float = 0.85
    gravity: float = GRAVITY
    ball_weight_min: float = 0.05  # the network's ball weight below which it has let the ball go
    catch_radius: float = 0.35  # palm to ball centre for a catch
    catch_delay_s: float = 0.5  # no catch this soon after a release
    shot_windup_s: float = 0.5  # shoot held this long releases the ball ...
    shot_release_height: float = 1.9  # ... or the ball rising above this height does
    torso_radius: float = 0.13  # capsule from the hips to the neck the ball cannot enter
    floor: float = 0.0
    # Dribble interaction: pivot height and momentum for dribble_height / dribble_frequency 0..1
    # (0.5 = the CMU dribbling mean: 0.64 m and 1.68 m/s).
    pivot_height: tuple = (0.34, 0.94)
    pivot_momentum: tuple = (0.9, 2.5)
    warmup_s: float = 1.0  # neutral frames run at reset so the first pose is settled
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


# -- skeletons ------------------------------------------------------------------------------------------

def skeleton_for_bundle(bundle: Bundle, path=None, search=()) -> Skeleton:
    """The character skeleton for a bundle: from `path` (a BVH of the character), else from the
    bundle's metadata when it carries rest offsets, else from one of the bundle's training clips
    found in the `search` folders (default: the bundle's own folder; an installed extension has
    no repository around it to look in)."""
    from .library import load_clip

    if path is not None:
        return load_clip(path, remove_tpose=False, use_sidecar=False).skeleton
    meta = bundle.metadata.get("skeleton") or {}
    if "offsets" in meta and "parents" in meta:
        tails = meta.get("tails")
        tails = None if tails is None else np.array([[np.nan] * 3 if t is None else t for t in tails], dtype=float)
        return Skeleton(meta["names"], meta["parents"], np.asarray(meta["offsets"], dtype=float), tails)
    clips = [c for c in (bundle.metadata.get("dataset") or {}).get("clips") or [] if c]
    folders = list(search) or ([Path(bundle.path).parent] if bundle.path else [])
    for folder in folders:
        for name in clips:
            if not isinstance(name, str) or safe_component(name) != name:  # metadata is data: no "../x", no "/x"
                continue
            candidate = Path(folder) / name
            if candidate.is_file():
                skeleton = load_clip(candidate, remove_tpose=False, use_sidecar=False).skeleton
                if skeleton.names == bundle.skeleton_names:
                    return skeleton
    raise CourtsideError("the model bundle does not carry its skeleton's rest offsets and none of its training "
                         "clips was found; give the character's skeleton (a BVH file of it)", bundle.path)


# -- small maths on (N, ..., 2 / 3) arrays --------------------------------------------------------------

def _cs(facing, ndim):
    shape = (len(facing),) + (1,) * (ndim - 2)
    return facing[:, 0].reshape(shape), facing[:, 1].reshape(shape)


def _to_local(facing, v):
    """World vectors (N, ..., >=2) into the frames whose x axis is facing (N, 2) (xy turned, rest kept)."""
    c, s = _cs(facing, v.ndim)
    out = np.array(v, dtype=float)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = -s * v[..., 0] + c * v[..., 1]
    return out


def _to_world(facing, v):
    c, s = _cs(facing, v.ndim)
    out = np.array(v, dtype=float)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def _clip(x, low, high):
    """np.clip(x, low, high) (its very definition: min(max(x, low), high)) without the wrapper's
    argument handling, which costs more than the clip on these small arrays."""
    return np.minimum(np.maximum(x, low), high)


def _unit(v, eps=1e-9):
    return v / np.maximum(_norm(v, True), eps)


def _cross(a, b):
    """np.cross for (..., 3) arrays without its axis bookkeeping (the hot path calls it often)."""
    # (np.broadcast_shapes costs more than the products here: only called when the shapes differ)
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _yaw_vec(yaw):
    out = np.empty(np.shape(yaw) + (2,))  # (np.stack costs more than the maths on these small arrays)
    np.cos(yaw, out=out[..., 0])
    np.sin(yaw, out=out[..., 1])
    return out


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def rotations_from_axes(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World rotations (..., 4) whose bone axes motion_features.FORWARD_AXIS (-Y) and UP_AXIS (+Z) map onto the given
    world forward / up vectors (..., 3); up is kept, forward made orthogonal to it."""
    z = _unit(up)
    y = -forward
    y = _unit(y - np.add.reduce(y * z, axis=-1, keepdims=True) * z)  # (np.sum's reduction)
    m = np.empty(z.shape + (3,))  # columns x, y, z
    m[..., 1], m[..., 2] = y, z
    m[..., 0] = _cross(y, z)
    return quat.from_matrix(m)


def shot_velocity(start: np.ndarray, facing: np.ndarray, floor: float = 0.0, gravity: float = GRAVITY,
                  distance: float = SHOT_TARGET[0], rim: float = SHOT_TARGET[1], angle_deg: float = SHOT_ANGLE_DEG):
    """Release velocity (3,) of a set shot from `start` to a rim `distance` ahead along `facing`."""
    theta = math.radians(angle_deg)
    rise = rim - (float(start[2]) - floor)
    denom = 2 * math.cos(theta) ** 2 * (distance * math.tan(theta) - rise)
    speed = math.sqrt(gravity * distance ** 2 / denom) if denom > 0 else 7.0
    return np.array([*(np.asarray(facing) * speed * math.cos(theta)), speed * math.sin(theta)])


# -- the controller ---------------------------------------------------------------------------------------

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
        self.settings = settings or ControllerSettings()
        self.shared_ball = bool(self.settings.shared_ball if shared_ball is None else shared_ball)
        if owner is not None and not 0 <= int(owner) < int(characters):
            raise ValueError(f"ball owner {owner} is not one of the {characters} characters")
        self._start_owner = None if owner is None else int(owner)
        skeleton = getattr(skeleton, "skeleton", skeleton)  # a Clip of the character will do
        self.skeleton = skeleton if skeleton is not None else skeleton_for_bundle(self.bundle)
        names = self.skeleton.names
        expected = self.bundle.skeleton_names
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
            from .roles import detect_roles
            self.roles = detect_roles(self.skeleton)
        self.parents = self.skeleton.parents
        self._parent0 = np.where(self.parents < 0, 0, self.parents)
        self._root_joints = np.flatnonzero(self.parents < 0)  # (the skeleton's roots, usually one)
        self._ancestors = np.zeros((len(names), len(names)))  # [j, k] = 1: k is j or above it
        for j in range(len(names)):
            k = j
            while k >= 0:
                self._ancestors[j, k] = 1.0
                k = self.parents[k]
        self.posture_index = np.array([names.index(b) for b in self.layout.posture_bones])
        self.other_index = np.array([j for j in range(len(names)) if j not in set(self.posture_index)], dtype=int)
        # ... posed level by level (a level's parents are posed already), one product per level.
        self._other_levels, posed, waiting = [], set(self.posture_index.tolist()), list(self.other_index)
        while waiting:
            level = [j for j in waiting if self.parents[j] < 0 or self.parents[j] in posed]
            self._other_levels.append((np.array(level), self.parents[level], bool((self.parents[level] < 0).any())))
            posed.update(level)
            waiting = [j for j in waiting if j not in posed]
        self.root_joint = int(np.flatnonzero(self.parents < 0)[0])
        self.root_in_posture = int(np.flatnonzero(self.posture_index == self.root_joint)[0]) \
            if self.root_joint in self.posture_index else None
        self._legs = []
        for side in ("left", "right"):
            chain = [self.roles.get(f"{side}_{part}") for part in ("upper_leg", "lower_leg", "foot")]
            self._legs.append([names.index(n) for n in chain] if all(n in names for n in chain) else None)
        offsets = self.skeleton.offsets
        self._leg_length = [0.0 if c is None else float(np.linalg.norm(offsets[c[1]]) + np.linalg.norm(offsets[c[2]]))
                            for c in self._legs]
        # The legs the foot IK works on, as arrays so both legs go through one pass.
        self._leg_sides = np.array([k for k, c in enumerate(self._legs) if c is not None], dtype=int)
        self._leg_chains = np.array([c for c in self._legs if c is not None], dtype=int).reshape(-1, 3)
        self._leg_lengths = np.array([self._leg_length[k] for k in self._leg_sides])
        self._hands = [names.index(self.roles[f"{s}_hand"]) if self.roles.get(f"{s}_hand") in names else None
                       for s in ("left", "right")]
        self._arms = []  # (upper arm, forearm, hand) per side, for the steal's arm IK
        for side in ("left", "right"):
            chain = [self.roles.get(f"{side}_{part}") for part in ("upper_arm", "forearm", "hand")]
            self._arms.append([names.index(n) for n in chain] if all(n in names for n in chain) else None)
        self._hand_dir = [self._child_direction(h) for h in self._hands]
        self._feet = []
        for side in ("left", "right"):
            toe = self.roles.get(f"{side}_toe") or self.roles.get(f"{side}_foot")
            j = names.index(toe) if toe in names else None
            tail = None if j is None or np.isnan(self.skeleton.tails[j, 0]) else self.skeleton.tails[j]
            self._feet.append((j, tail))
        # The same as index arrays, so both feet (both palms) take one matrix product (a missing
        # tail is a zero offset: adding the 0 changes nothing).
        self._foot_sides = np.array([k for k, (j, _) in enumerate(self._feet) if j is not None], dtype=int)
        self._foot_joints = np.array([self._feet[k][0] for k in self._foot_sides], dtype=int)
        self._foot_tails = np.array([np.zeros(3) if self._feet[k][1] is None else self._feet[k][1]
                                     for k in self._foot_sides], dtype=float).reshape(-1, 3, 1)
        self._palm_sides = np.array([k for k, h in enumerate(self._hands) if h is not None], dtype=int)
        self._palm_joints = np.array([self._hands[k] for k in self._palm_sides], dtype=int)
        self._palm_dirs = np.array([self._hand_dir[k] for k in self._palm_sides], dtype=float).reshape(-1, 3, 1)
        neck = self.roles.get("neck") or self.roles.get("head")
        self._neck = names.index(neck) if neck in names else None
        self.contact_count = len(self.layout.contact_bones)
        self._styles = self._make_styles(style, user_styles)
        self._blend_weights = {}  # (control_strength, bias) -> the blend's weight curve (1, 30, 1)
        self.reset(positions, yaws, inputs)

    # ---- set-up ----
    def _child_direction(self, joint):
        if joint is None:
            return None
        sk = self.skeleton
        for child in sk.children(joint):
            if np.linalg.norm(sk.offsets[child]) > 1e-6:
                return sk.offsets[child] / np.linalg.norm(sk.offsets[child])
        tail = sk.tails[joint]
        if not np.isnan(tail[0]) and np.linalg.norm(tail) > 1e-6:
            return tail / np.linalg.norm(tail)
        return sk.offsets[joint] / max(np.linalg.norm(sk.offsets[joint]), 1e-9)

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

    def reset(self, positions=None, yaws=None, inputs=None):
        """Put every character back at its start, from the mean pose of the training data (or from
        network input rows `inputs` = (x (N, in), g (N, gating)), raw values), then run warm-up frames."""
        n, s = self.n, self.settings
        pos = np.zeros((n, 3))
        if positions is not None:
            given = np.asarray(positions, dtype=float).reshape(n, -1)  # (N, 2) or (N, 3)
            pos[:, :min(given.shape[1], 3)] = given[:, :3]
        else:
            pos[:, 1] = 1.5 * np.arange(n)
        pos[:, 2] = s.floor
        self.root_pos = pos
        self.root_yaw = np.zeros(n) if yaws is None else np.broadcast_to(np.asarray(yaws, dtype=float), (n,)).copy()
        if not (np.isfinite(pos).all() and np.isfinite(self.root_yaw).all()):
            raise CourtsideError("the characters' start positions and facings must be finite numbers")
        self.heading = self.root_yaw.copy()
        self.spin_offset = np.zeros(n)
        self.spin_goal = np.zeros(n)
        self.spin_speed = np.zeros(n)  # rad/s, signed (positive: left)
        self.spin_weight = np.zeros(n)  # 0: the network's own root motion, 1: the spin's
        self.spin_velocity = np.zeros((n, 2))  # the world travel velocity held during a spin
        self.pivot_side = np.full(n, -1)  # the foot the spin pivots on (0 left, 1 right, -1 the root)
        self._spin_step = np.zeros(n)
        self._heading_step = np.zeros(n)
        self._pivot_weight = np.zeros(n)
        self.steal_weight = np.zeros(n)  # the steal's arm IK, 0..1
        self.steal_side = np.zeros(n, dtype=int)  # the stealing hand (0 left, 1 right)
        self.steal_block = np.zeros(n)  # seconds until the character may steal (it just lost the ball)
        self.owner = self._start_owner if self.shared_ball else None
        self._handover_left = 0.0
        self._handover_offset = np.zeros(3)
        self.pending_turn = np.zeros(n)
        self.frame = 0
        self._accumulator = 0.0
        self.noise = [StyleNoise(st, self.bundle["control.latent_std"]) if self.bundle.has_control_model else None
                      for st in self._styles]
        bones, c = len(self.posture_index), self.contact_count
        self.traj = np.zeros((n, SAMPLES, CONTROL_PER_KEY))
        self.ball_hist = np.zeros((n, PAST + 1, 3))
        self.ball_vel_hist = np.zeros((n, PAST + 1, 3))
        self.contact_hist = np.zeros((n, PAST + 1, c))
        self.phase_hist = np.zeros((n, PAST + 1, c, 2))
        self.phase_future = np.zeros((n, PHASE_KEYS, c, 2))
        self.posture = np.zeros((n, bones, 4, 3))  # world: position, forward, up, velocity
        self.local_rot = np.broadcast_to(quat.identity(), (n, len(self.skeleton), 4)).copy()
        self.ball_free = np.zeros(n, dtype=bool)
        self.ball_pos = np.zeros((n, 3))
        self.ball_vel = np.zeros((n, 3))
        self.since_release = np.full(n, 1e9)
        self.shoot_time = np.zeros(n)
        self.contacts = np.zeros((n, c))
        self.actions = np.zeros((n, len(LABELS)))
        self.lock_pos = np.zeros((n, 2, 3))
        self.lock_weight = np.zeros((n, 2))
        self.locked = np.zeros((n, 2), dtype=bool)
        self.unlocked_s = np.zeros((n, 2))
        if inputs is None:
            x = np.broadcast_to(self.runtime.x_mean.astype(float), (n, self.layout.input_size)).copy()
            g = np.broadcast_to(self.runtime.g_mean.astype(float), (n, self.layout.gating_size)).copy()
            x = self._neutral_inputs(x)
        else:
            x, g = (np.asarray(a, dtype=float).reshape(n, -1) for a in inputs)
        self.load_inputs(x, g)
        self._pose()
        for _ in range(int(round(s.warmup_s * FPS))):
            self._tick(np.broadcast_to(_NEUTRAL, (n, len(CONTROL_CHANNELS))))
        # The feet lock afresh where the settled pose puts them (not where the mean pose had them).
        self.locked[:] = False
        self.lock_weight[:] = 0.0
        self.frame = 0
        self._start_state = self._capture()
        if not np.isfinite(self._start_state[0]).all():
            raise CourtsideError("the network gives non-finite values from its start pose (a corrupt or "
                                 "overflowing network)", self.bundle.path)
        self.recoveries = np.zeros(n, dtype=int)  # network frames a character's state was restored after
        self._recovering = np.zeros(n, dtype=bool)
        self._last_finite = self._start_state

    def _neutral_inputs(self, x):
        """The mean input, made a consistent standing-still state: no root motion, facing ahead."""
        L = self.layout
        control = x[:, L.input("control")].reshape(self.n, KEYS, CONTROL_PER_KEY)
        control[..., 0:2] = 0.0
        control[..., 2:4] = (1.0, 0.0)
        control[..., 4:6] = 0.0
        control[..., ACTIONS] = control[..., ACTIONS].clip(0, 1)
        control[..., 12 + STAND], control[..., 12 + MOVE] = 1.0, 0.0
        x[:, L.input("control")] = control.reshape(self.n, -1)
        posture = x[:, L.input("posture")].reshape(self.n, -1, 12)
        posture[..., 9:12] = 0.0
        x[:, L.input("posture")] = posture.reshape(self.n, -1)
        contacts = x[:, L.input("contacts")].reshape(self.n, BALL_KEYS, -1)
        x[:, L.input("contacts")] = (contacts > 0.5).astype(float).reshape(self.n, -1)
        return x

    # ---- state <-> network rows ----
    def load_inputs(self, x: np.ndarray, g: np.ndarray):
        """Set the buffers from raw network input rows (N, in), (N, gating) at the current roots: the
        keys are taken as they are and the samples between keys interpolated."""
        L, n = self.layout, self.n
        facing = _yaw_vec(self.root_yaw)
        control = x[:, L.input("control")].reshape(n, KEYS, CONTROL_PER_KEY)
        world = self._control_to_world(control, facing, self.root_pos)
        self.traj = _interpolate_keys(world, KEY_STEP)
        self.traj[..., 2:4] = _unit(self.traj[..., 2:4])
        posture = x[:, L.input("posture")].reshape(n, -1, 12)
        self.posture = self._posture_to_world(posture, facing, self.root_pos)
        ball = x[:, L.input("ball")].reshape(n, BALL_KEYS, 7)
        w = ball[..., :1]
        known = w > 1e-6
        pos_local = np.where(known, ball[..., 1:4] / np.where(known, w, 1.0), FAR)
        vel_local = np.where(known, ball[..., 4:7] / np.where(known, w, 1.0), 0.0)
        ball_pos = _to_world(facing, pos_local) + self.root_pos[:, None]
        self.ball_hist = _interpolate_keys(ball_pos, KEY_STEP)
        self.ball_vel_hist = _interpolate_keys(_to_world(facing, vel_local), KEY_STEP)
        self.ball_pos = self.ball_hist[:, -1].copy()
        self.ball_vel = self.ball_vel_hist[:, -1].copy()
        self.ball_free = ~known[:, -1, 0]
        contacts = x[:, L.input("contacts")].reshape(n, BALL_KEYS, -1)
        self.contact_hist = _interpolate_keys(contacts, KEY_STEP)
        self.contacts = contacts[:, -1].copy()
        phases = g[:, L.gate()].reshape(n, KEYS, self.contact_count, 2)
        self.phase_hist = _interpolate_keys(phases[:, :PAST_KEYS + 1], KEY_STEP)
        self.phase_future = phases[:, PAST_KEYS:].copy()
        self.actions = control[:, PAST_KEYS, ACTIONS].copy()
        if self.shared_ball:  # one ball: the owner's (character 0's when none owns it), seen by everyone
            source = 0 if self.owner is None else self.owner
            for a in (self.ball_hist, self.ball_vel_hist, self.ball_pos, self.ball_vel):
                a[:] = a[source]
            self.ball_free[:] = self.owner is None
            if self.owner is not None and not known[self.owner, -1, 0]:  # the owner's row has no ball: in front
                self.ball_pos[:] = self.root_pos[self.owner] + [0.0, 0.0, 0.5]
                self.ball_pos[:, :2] += 0.3 * facing[self.owner]
                self.ball_hist[:] = self.ball_pos[:, None]
                self.ball_vel[:], self.ball_vel_hist[:] = 0.0, 0.0

    def _control_to_world(self, control, facing, origin):
        """Control rows (N, K, 17) in the root frames `facing` at `origin` -> world rows."""
        out = np.array(control, dtype=float)
        out[..., _PLANAR] = _to_world(facing, control[..., _PLANAR])  # every 2-d vector at once
        out[..., 0:2] += origin[:, None, :2]
        return out

    def _posture_to_world(self, posture, facing, origin):
        """(N, B, 12) root-frame posture -> (N, B, 4, 3) world position, forward, up, velocity."""
        p = posture.reshape(posture.shape[:2] + (4, 3))
        out = _to_world(facing, p.reshape(len(p), -1, 3)).reshape(p.shape)
        out[:, :, 0] += origin[:, None]
        out[:, :, 1] = _unit(out[:, :, 1])
        out[:, :, 2] = _unit(out[:, :, 2])
        return out

    def build_inputs(self):
        """(x, g) raw network inputs (N, in), (N, gating) from the buffers, in the current root frames."""
        n = self.n
        facing = _yaw_vec(self.root_yaw)
        origin = self.root_pos
        rows = self.traj[:, KEY_SAMPLES]
        control = np.array(rows)
        planar = rows[..., _PLANAR]  # (N, 13, 5, 2) every 2-d vector, turned at once
        planar[..., 0, :] -= origin[:, None, :2]
        control[..., _PLANAR] = _to_local(facing, planar)
        p = self.posture
        relative = np.array(p)  # positions relative to the root, then all four vectors turned at once
        relative[:, :, 0] -= origin[:, None]
        posture = _to_local(facing, relative.reshape(n, -1, 3)).reshape(p.shape)
        ball = self.ball_hist[:, BALL_SAMPLES]
        root_xy = self.traj[:, BALL_SAMPLES, 0:2]
        dist = _norm(ball[..., :2] - root_xy)
        w = _clip(1.0 - dist / BALL_CONTROL_RADIUS, 0.0, 1.0)[..., None]
        # positions and velocities turned at once
        ball_local, ball_vel = np.split(_to_local(facing, np.concatenate(
            [ball - origin[:, None], self.ball_vel_hist[:, BALL_SAMPLES]], axis=1)), 2, axis=1)
        ball_in = np.concatenate([w, w * ball_local, w * ball_vel], axis=-1)
        contacts = self.contact_hist[:, BALL_SAMPLES]
        bones = len(self.posture_index)
        x = np.concatenate([control.reshape(n, -1), posture.reshape(n, -1), ball_in.reshape(n, -1),
                            contacts.reshape(n, -1), np.zeros((n, KEYS)), np.zeros((n, KEYS * 6)),
                            np.full((n, bones), OPPONENT_RADIUS)], axis=1)
        phases = np.concatenate([self.phase_hist[:, KEY_SAMPLES[:PAST_KEYS]], self.phase_future], axis=1)
        return x, phases.reshape(n, -1)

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
            values = np.broadcast_to(control_values(controls), (self.n, len(CONTROL_CHANNELS)))
            deltas = [turn_delta(controls)] * self.n
        # The boundary: whatever came in (a pad, a curve, a script), the network sees values in range.
        values = sanitise_controls(values)
        deltas = [_safe_turn_delta(d) for d in deltas]
        dt = _safe_dt(dt)
        # A turn given in radians for this step (a live pad) is applied over this step's frames, and
        # its rate drives the target trajectory; otherwise `turn` is a rate.
        given = np.array([d is not None for d in deltas])
        if given.any():
            self.pending_turn += np.array([d or 0.0 for d in deltas])
            rate = np.array([d or 0.0 for d in deltas]) / max(dt, 1e-6)
            turn_rate = max(self.settings.turn_rate, 1e-9)
            limit = 2.0 * max(1.0, TURN_RATE_MAX / turn_rate)  # twice the fastest a mapper asks for
            values[given, 2] = np.clip(rate[given] / turn_rate, -limit, limit)
        self._accumulator += dt
        ticks = int(math.floor(self._accumulator * FPS + 1e-6))
        self._accumulator -= ticks / FPS
        for k in range(ticks):
            share = np.where(given, self.pending_turn / (ticks - k), np.nan)
            self.pending_turn = np.where(given, self.pending_turn - share, self.pending_turn)
            self._tick(values, share)
            self._recover()
        return self.results()

    # ---- recovery from a non-finite state ----
    def _capture(self) -> tuple:
        """The whole state as one (N, values) float array (one copy per frame: cheap), plus a shared
        ball's owner and hand-over."""
        packed = np.concatenate([getattr(self, name).reshape(self.n, -1) for name in _STATE], axis=1, dtype=float)
        shared = tuple(copy.copy(getattr(self, name)) for name in _SHARED_STATE) if self.shared_ball else None
        return packed, shared

    def _restore(self, state: tuple, rows: np.ndarray) -> None:
        packed, shared = state
        start = 0
        for name in _STATE:
            current = np.array(getattr(self, name))  # a fresh array: never one a snapshot shares
            width = current.size // self.n
            current[rows] = packed[rows, start:start + width].reshape((len(rows),) + current.shape[1:])
            setattr(self, name, current)
            start += width
        if shared is not None:
            for name, value in zip(_SHARED_STATE, shared):
                setattr(self, name, copy.copy(value))

    def _recover(self) -> None:
        """After a network frame: a character whose state holds NaN or inf (the network's output
        overflowed, or a caller wrote into the state) gets its last finite state back; when it goes
        non-finite again straight after, its start pose (as `reset` left it). Each is counted in
        `recoveries`. With a shared ball the characters share its state, so all of them go back."""
        state = self._capture()
        bad = ~np.isfinite(state[0]).all(axis=1)
        if bad.any():
            rows = np.arange(self.n) if self.shared_ball else np.flatnonzero(bad)
            again = rows[self._recovering[rows]]
            self._restore(self._last_finite, rows)
            if len(again):
                self._restore(self._start_state, again)
            self.recoveries[bad] += 1
            self._recovering[:] = False
            self._recovering[rows] = True
            state = self._capture()
        else:
            self._recovering[:] = False
        self._last_finite = state

    def _tick(self, values: np.ndarray, heading_step=None):
        self._blend_target(values, heading_step)
        self._spin_root()
        x, g = self.build_inputs()
        x_norm, g_norm = self.runtime.normalise(x, g)
        self._apply_style(x_norm)
        y = self.runtime.denormalise(self.runtime.forward(x_norm, g_norm))
        self.apply_outputs(y, values)
        self.frame += 1

    def _apply_style(self, x_norm):
        active = [i for i, st in enumerate(self._styles) if not st.deterministic]
        if not active:
            return
        block = self.layout.input("control")
        z = self.runtime.encode(x_norm[active, block])
        eps = np.stack([self.noise[i].sample(DT) * self._styles[i].amplitude for i in active])
        x_norm[active, block] = self.runtime.decode(z + eps.astype(np.float32))

    # ---- controls -> target trajectory ----
    def _blend_target(self, values: np.ndarray, heading_step=None):
        s, n = self.settings, self.n
        move = values[:, 0:2].copy()
        norm = _norm(move, True)
        move = np.where(norm > 1.0, move / np.maximum(norm, 1e-9), move)
        magnitude = np.minimum(norm[:, 0], 1.0)
        turn, sprint, spin = values[:, 2], _clip(values[:, 3], 0, 1), values[:, 4]
        interaction = values[:, 5:7]
        d_height, d_freq = values[:, 7], values[:, 8]
        hold, shoot = _clip(values[:, 9], 0, 1), _clip(values[:, 10], 0, 1)
        # Heading and spin state.
        rate = turn * s.turn_rate
        step = rate * DT if heading_step is None else np.where(np.isnan(heading_step), rate * DT, heading_step)
        self.heading = self.heading + step
        self._heading_step = step
        self._spin_control(spin)
        # Target over the 30 future samples. The facing is the heading plus the spin so far: the spin
        # itself turns the root (`_spin_root`), so the network is asked to keep the facing it has.
        tau = np.arange(1, PAST + 1) / FPS  # (30,)
        heading = self.heading[:, None] + rate[:, None] * tau  # (N, 30)
        facing = _yaw_vec(heading + self.spin_offset[:, None])  # (N, 30, 2)
        speed = magnitude * (s.walk_speed + sprint * (s.sprint_speed - s.walk_speed))
        m_dir = _unit(move)
        c, si = np.cos(heading), np.sin(heading)
        velocity = np.empty(heading.shape + (2,))
        velocity[..., 0] = c * m_dir[:, None, 0] - si * m_dir[:, None, 1]
        velocity[..., 1] = si * m_dir[:, None, 0] + c * m_dir[:, None, 1]
        velocity *= speed[:, None, None]
        has_ball = self.has_ball.astype(float)
        self._spin_travel(velocity[:, 0])
        self._steal_control(values[:, 11])
        moving = _smoothstep(np.minimum(speed, 1.0))
        actions = np.zeros((n, len(LABELS)))
        actions[:, STAND], actions[:, MOVE] = 1.0 - moving, moving
        actions[:, HOLD] = has_ball * np.maximum(hold, shoot)
        actions[:, SHOOT] = has_ball * shoot
        actions[:, DRIBBLE] = has_ball * (1.0 - np.maximum(hold, shoot))
        # PFNN-style blend into the predicted future samples.
        future = self.traj[:, NOW + 1:]
        strength = s.control_strength

        def weight(bias):  # the curves only depend on the settings: kept (read-only) per value
            key = (strength, bias)
            w = self._blend_weights.get(key)
            if w is None:
                if len(self._blend_weights) > 16:  # settings changed often: start afresh
                    self._blend_weights.clear()
                w = self._blend_weights[key] = (strength * (1.0 - (1.0 - tau) ** bias))[None, :, None]
                w.flags.writeable = False
            return w

        w_pos, w_dir, w_vel, w_act = (weight(b) for b in (s.position_bias, s.direction_bias, s.velocity_bias,
                                                             s.action_bias))
        if self.spin_weight.any():  # spinning: the future is the held travel and facing, not the network's
            ws = self.spin_weight[:, None, None]
            w_pos, w_dir, w_vel = (np.maximum(w, ws) for w in (w_pos, w_dir, w_vel))
        pred = self.traj[:, NOW:, 0:2]
        deltas = pred[:, 1:] - pred[:, :-1]  # (np.diff, without its wrapper)
        blended = deltas + (velocity * DT - deltas) * w_pos
        future[..., 0:2] = self.traj[:, NOW, None, 0:2] + np.cumsum(blended, axis=1)
        pred_yaw = np.arctan2(future[..., 3], future[..., 2])
        target_yaw = np.arctan2(facing[..., 1], facing[..., 0])
        future[..., 2:4] = _yaw_vec(pred_yaw + _wrap(target_yaw - pred_yaw) * w_dir[..., 0])
        future[..., 4:6] += (velocity - future[..., 4:6]) * w_vel
        future[..., ACTIONS] += (actions[:, None] - future[..., ACTIONS]) * w_act
        # Dribble interaction: where (interaction vector), how high, how fast.
        w_piv = weight(s.pivot_bias)[..., 0] * has_ball[:, None]
        wants = _norm(interaction) > 0.1
        if wants.any():
            local = _unit(interaction)
            c2, s2 = facing[..., 0], facing[..., 1]
            world = np.stack([c2 * local[:, None, 0] - s2 * local[:, None, 1],
                              s2 * local[:, None, 0] + c2 * local[:, None, 1]], axis=-1)
            wp = (w_piv * wants[:, None])[..., None]
            future[..., 6:8] += (world - future[..., 6:8]) * wp
        for column, value, (low, high) in ((8, d_height, s.pivot_height), (11, d_freq, s.pivot_momentum)):
            set_ = np.abs(value - 0.5) > 0.01
            if set_.any():
                goal = low + _clip(value, 0, 1) * (high - low)
                wv = w_piv * set_[:, None]
                future[..., column] += (goal[:, None] - future[..., column]) * wv
        self._shoot_input = shoot

    # ---- spin ----
    def _spin_control(self, spin):
        """The spin's angle (`spin_offset`) and angular speed from the spin trigger: held, it turns
        at `spin * spin_rate` (ramping in over `spin_ramp_s`); released, it finishes the revolution in
        the spin's direction, slowing into it. Leaves this frame's turn in `_spin_step`."""
        s = self.settings
        spinning = np.abs(spin) > 0.05
        remaining = self.spin_goal - self.spin_offset
        finishing = ~spinning & (np.abs(remaining) > 1e-9)
        rise, fall = DT / max(s.spin_ramp_s, 1e-6), DT / max(s.spin_blend_out_s, 1e-6)
        if not (spinning.any() or finishing.any()):  # no spin (most frames): what the general case ends with
            self.spin_offset, self.spin_goal, self.spin_speed = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
            self._spin_step = np.zeros(self.n)
            self.spin_weight = _clip(self.spin_weight - fall, 0.0, 1.0)
            return
        direction = np.sign(np.where(spinning, spin, remaining))
        accel = s.spin_rate / max(s.spin_ramp_s, 1e-6)
        # Finishing: the speed that stops at the goal under the ramp's deceleration (never below 10 %).
        stopping = np.maximum(np.sqrt(2.0 * accel * np.abs(remaining)), 0.1 * s.spin_rate)
        want = np.where(spinning, spin * s.spin_rate,
                        np.where(finishing, direction * np.minimum(s.spin_rate, stopping), 0.0))
        self.spin_speed = self.spin_speed + _clip(want - self.spin_speed, -accel * DT, accel * DT)
        step = self.spin_speed * DT
        # Released: never past the goal (the next whole revolution in the spin's direction).
        step = np.where(finishing, np.where(direction > 0, _clip(step, 0.0, remaining),
                                            _clip(step, remaining, 0.0)), step)
        step = np.where(spinning | finishing, step, 0.0)
        self.spin_offset = self.spin_offset + step
        goal = np.where(direction > 0, np.ceil(self.spin_offset / (2 * np.pi) - 1e-9),
                        np.floor(self.spin_offset / (2 * np.pi) + 1e-9)) * 2 * np.pi
        self.spin_goal = np.where(spinning, goal, self.spin_goal)
        done = ~spinning & (np.abs(self.spin_goal - self.spin_offset) <= 1e-9)
        self.spin_offset = np.where(done, 0.0, self.spin_offset)
        self.spin_goal = np.where(done, 0.0, self.spin_goal)
        self.spin_speed = np.where(done, 0.0, self.spin_speed)
        self._spin_step = step
        active = np.abs(step) > 0
        starting = active & (self.spin_weight == 0)
        if starting.any():  # the travel velocity at the start is held (the network's current one)
            self.spin_velocity[starting] = self.traj[starting, NOW, 4:6]
            self.pivot_side[starting] = -1
        self.spin_weight = _clip(self.spin_weight + np.where(active, rise, -fall), 0.0, 1.0)

    def _spin_travel(self, target_velocity):
        """The travel velocity a spin keeps in the world follows the stick's target slowly."""
        spinning = self.spin_weight > 0
        if spinning.any():
            k = 1.0 - math.exp(-DT / max(self.settings.spin_velocity_tau_s, 1e-6))
            self.spin_velocity[spinning] += (target_velocity[spinning] - self.spin_velocity[spinning]) * k

    def _spin_root(self):
        """Turn each spinning character rigidly by this frame's spin: about its planted foot when slow
        (`spin_pivot_speed`), about the root when moving; root, facing, posture, a held ball, the past
        facings and (pivoting) the foot locks go round together, so in the root frame the body and its
        facing history are unchanged and the world trajectory (positions, velocities) turns the other
        way: the network keeps its posture and its travel."""
        step = self._spin_step
        turning = np.abs(step) > 0
        self._pivot_weight = np.zeros(self.n)
        if not turning.any():
            return
        s = self.settings
        # The pivot foot: kept while it stays locked; else the spin's side (left for a left spin), else the other.
        keep = (self.pivot_side >= 0) & self.locked[np.arange(self.n), np.maximum(self.pivot_side, 0)]
        first = np.where(step > 0, 0, 1)
        choice = np.where(self.locked[np.arange(self.n), first], first,
                          np.where(self.locked[np.arange(self.n), 1 - first], 1 - first, -1))
        self.pivot_side = np.where(turning, np.where(keep, self.pivot_side, choice), self.pivot_side)
        foot = self.lock_pos[np.arange(self.n), np.maximum(self.pivot_side, 0)]
        # A foot (far) away from the root is no pivot: the body would swing round it.
        near = _norm(foot[:, :2] - self.root_pos[:, :2]) < s.spin_pivot_reach_m
        self.pivot_side = np.where(near, self.pivot_side, -1)
        on_foot = self.pivot_side >= 0
        speed = _norm(self.spin_velocity)
        self._pivot_weight = np.where(turning & on_foot, 1.0 - _smoothstep(speed / max(s.spin_pivot_speed, 1e-6)),
                                      0.0)
        pivot = self.root_pos + (foot - self.root_pos) * self._pivot_weight[:, None]
        pivot[:, 2] = 0.0
        c, si = np.cos(step), np.sin(step)

        def about(points, rows, shift=True):  # turn (rows, ..., 3) points about the pivot (vectors: shift=False)
            p = pivot[rows].reshape((-1,) + (1,) * (points.ndim - 2) + (3,)) if shift else 0.0
            cc = c[rows].reshape((-1,) + (1,) * (points.ndim - 2))
            ss = si[rows].reshape((-1,) + (1,) * (points.ndim - 2))
            d = points - p
            out = np.array(points)
            out[..., 0] = cc * d[..., 0] - ss * d[..., 1]
            out[..., 1] = ss * d[..., 0] + cc * d[..., 1]
            if shift:
                out[..., :2] += p[..., :2]
            return out

        rows = np.flatnonzero(turning)
        self.root_pos[rows] = about(self.root_pos[rows], rows)
        self.root_yaw[rows] = _wrap(self.root_yaw[rows] + step[rows])
        self.posture[rows, :, 0] = about(self.posture[rows, :, 0], rows)
        for k in (1, 2, 3):
            self.posture[rows, :, k] = about(self.posture[rows, :, k], rows, shift=False)
        pivots = rows[self._pivot_weight[rows] > 0]  # pivoting: the locks go round (the pivot's stays)
        if len(pivots):
            self.lock_pos[pivots] = about(self.lock_pos[pivots], pivots)
        self.traj[rows, NOW, 0:2] = self.root_pos[rows, :2]
        # The past facings go round too: the network, which never saw a turn this fast, sees none (its
        # past positions and velocities stay where they were in the world).
        facings = np.concatenate([self.traj[rows, :NOW, 2:4], np.zeros((len(rows), NOW, 1))], axis=-1)
        self.traj[rows, :NOW, 2:4] = about(facings, rows, shift=False)[..., :2]
        self.traj[rows, NOW, 2:4] = _yaw_vec(self.root_yaw[rows])
        for i in rows:  # a ball the character holds goes round with it
            if not self.has_ball[i]:
                continue
            ball_rows = slice(None) if self.shared_ball else [i]
            sel = np.full(len(self.ball_pos[ball_rows]), i)
            for a, shift in ((self.ball_pos, True), (self.ball_vel, False)):
                a[ball_rows] = about(a[ball_rows], sel, shift)
            self.ball_hist[ball_rows, PAST] = self.ball_pos[ball_rows]
            self.ball_vel_hist[ball_rows, PAST] = self.ball_vel[ball_rows]

    # ---- steal ----
    @property
    def has_ball(self) -> np.ndarray:
        """(N,) bool: the character controls a ball (its own; with a shared ball: it is the owner)."""
        if self.shared_ball:
            return np.arange(self.n) == (-1 if self.owner is None else self.owner)
        return ~self.ball_free

    def _steal_control(self, steal):
        """Shared ball: a character without the ball pressing steal with the ball in reach of a
        shoulder reaches for it with the nearer hand (the arm IK's weight blends in)."""
        if not self.shared_ball:
            return
        s = self.settings
        ball = self.ball_pos[0]
        shoulders = np.full((self.n, 2, 3), np.inf)
        for side, chain in enumerate(self._arms):
            if chain is not None:
                shoulders[:, side] = self.g_pos[:, chain[0]]
        flat = _norm(shoulders[..., :2] - ball[:2])  # (N, 2)
        nearer = np.argmin(flat, axis=1)
        reach = flat[np.arange(self.n), nearer] < s.steal_reach_m
        self.steal_block = np.maximum(self.steal_block - DT, 0.0)
        want = (np.asarray(steal) > 0.5) & reach & ~self.has_ball & (self.steal_block <= 0)
        fresh = want & (self.steal_weight == 0)
        self.steal_side = np.where(fresh, nearer, self.steal_side)
        rise, fall = DT / max(s.steal_blend_in_s, 1e-6), DT / max(s.steal_blend_out_s, 1e-6)
        self.steal_weight = _clip(self.steal_weight + np.where(want, rise, -fall), 0.0, 1.0)

    def _arm_ik_step(self, g_rot, g_pos) -> bool:
        """The steal: the stealing hand's palm is guided to the ball's surface (the ball where it will
        be this frame), by the steal weight; the hand keeps its world rotation."""
        active = self.steal_weight > 0
        if not active.any():
            return False
        ball = self.ball_pos + self.ball_vel * DT
        changed = False
        left = np.stack([-np.sin(self.root_yaw), np.cos(self.root_yaw), np.zeros(self.n)], axis=-1)
        for side, chain in enumerate(self._arms):
            rows = active & (self.steal_side == side)
            if chain is None or self._hands[side] is None or not rows.any():
                continue
            upper, middle, hand = chain
            palm_offset = HAND_OFFSET * (_matrix(g_rot[:, self._hands[side]]) @ self._hand_dir[side])
            shoulder, wrist = g_pos[:, upper], g_pos[:, hand]
            surface = ball - self.settings.ball_radius * _unit(ball - shoulder)
            goal = wrist + (surface - palm_offset - wrist) * self.steal_weight[:, None]
            elbow, swing = two_bone_ik(shoulder, g_pos[:, middle], wrist, goal, left)
            elbow = np.where(rows[:, None], elbow, quat.identity())
            swing = np.where(rows[:, None], swing, quat.identity())
            apply_two_bone(g_rot, upper, middle, elbow, swing)
            changed = True
        return changed

    # ---- network outputs -> state ----
    def apply_outputs(self, y: np.ndarray, values: np.ndarray | None = None):
        """Advance the state by one frame with the raw (de-normalised) outputs y (N, out)."""
        L, s, n = self.layout, self.settings, self.n
        root = y[:, L.output("root")]
        stand = _clip(root[:, ROOT_ACTIONS][:, STAND], 0.0, 1.0)
        fade = 1.0 - _clip((stand - s.stand_fade_from) / max(1.0 - s.stand_fade_from, 1e-6), 0.0, 1.0)
        old_facing = _yaw_vec(self.root_yaw)
        delta = np.zeros((n, 3))
        delta[:, :2] = root[:, 0:2] * fade[:, None]
        delta = _to_world(old_facing, delta)
        dyaw = root[:, 2] * fade
        ws = self.spin_weight
        spin = ws.any()
        if spin:  # a spin turns the root itself (`_spin_root`) and keeps the travel velocity in the world
            delta[:, :2] += (self.spin_velocity * DT - delta[:, :2]) * ws[:, None]
            dyaw = dyaw + (self._heading_step - dyaw) * ws
        self.root_pos = self.root_pos + delta
        self.root_yaw = _wrap(self.root_yaw + dyaw)
        facing = _yaw_vec(self.root_yaw)
        # Trajectory: one sample on; the current one from the root output; the future predicted.
        current = np.zeros((n, CONTROL_PER_KEY))
        current[:, 0:2] = self.root_pos[:, :2]
        current[:, 2:4] = facing
        # velocity, pivot and momentum: root[:, 3:5], 5:7 and 8:10 into current 4:6, 6:8 and 9:11, at once
        current[:, _PLANAR[2:]] = _to_world(facing, root[:, _ROOT_PLANAR])
        if spin:
            current[:, 4:6] += (self.spin_velocity - current[:, 4:6]) * ws[:, None]
        current[:, 8] = root[:, 7]
        current[:, 11] = root[:, 10]
        current[:, ACTIONS] = root[:, ROOT_ACTIONS]
        self.actions = root[:, ROOT_ACTIONS].copy()
        future = y[:, L.output("future_control")].reshape(n, FUTURE_KEYS, CONTROL_PER_KEY)
        keys = np.concatenate([current[:, None], self._control_to_world(future, facing, self.root_pos)], axis=1)
        self.traj[:, :PAST] = self.traj[:, 1:PAST + 1]
        self.traj[:, NOW:] = _interpolate_keys(keys, KEY_STEP)
        self.traj[:, NOW:, 2:4] = _unit(self.traj[:, NOW:, 2:4])
        # Posture: 50/50 blend of the prediction and previous + velocity / fps.
        posture = self._posture_to_world(y[:, L.output("posture")].reshape(n, -1, 12), facing, self.root_pos)
        # (The step towards the extrapolation is limited, so a wild velocity cannot pull a bone away.)
        extrapolated = self.posture[:, :, 0] + posture[:, :, 3] / FPS
        pull = extrapolated - posture[:, :, 0]
        size = _norm(pull, True)
        pull *= np.minimum(1.0, s.posture_blend_limit / np.maximum(size, 1e-12))
        posture[:, :, 0] += (1.0 - s.posture_blend) * pull
        self.posture = posture
        # Contacts and phases.
        contacts = _clip(y[:, L.output("contacts")], 0.0, 1.0)
        self.contacts = contacts
        self.contact_hist[:, :PAST] = self.contact_hist[:, 1:]
        self.contact_hist[:, PAST] = contacts
        updates = y[:, L.output("phase_updates")].reshape(n, PHASE_KEYS, self.contact_count, 4)
        self.phase_future = advance_phases(self.phase_future, updates[..., :2], updates[..., 2:])
        self.phase_hist[:, :PAST] = self.phase_hist[:, 1:]
        self.phase_hist[:, PAST] = self.phase_future[:, 0]
        # Pose, then the ball (which needs the hands).
        self._pose()
        self._ball(y[:, L.output("ball")], facing, values)

    # ---- pose ----
    def _pose(self):
        s, n = self.settings, self.n
        g_rot = np.empty_like(self.local_rot)
        g_rot[:, self.posture_index] = rotations_from_axes(self.posture[:, :, 1], self.posture[:, :, 2])
        # Bones the network does not predict keep their local rotation.
        for joints, parents, has_root in self._other_levels:
            local = self.local_rot[:, joints]
            child = quat.multiply(g_rot[:, np.maximum(parents, 0)], local)
            g_rot[:, joints] = np.where((parents < 0)[None, :, None], local, child) if has_root else child
        root = np.empty((n, 3))
        if self.root_in_posture is not None:
            root[:] = self.posture[:, self.root_in_posture, 0]
        else:
            root[:] = self.root_pos + self.skeleton.offsets[self.root_joint]
        g_pos = self._positions(g_rot, root)
        if s.foot_ik and self._ik_step(g_rot, g_pos):
            g_pos = self._positions(g_rot, root)
        if self._arm_ik_step(g_rot, g_pos):
            g_pos = self._positions(g_rot, root)
        self.local_rot = self._locals(g_rot)
        self.root_translation = root
        self.g_rot, self.g_pos = g_rot, g_pos

    def _positions(self, g_rot, root):
        """World joint positions (N, J, 3) from world rotations and the root translation (one pass:
        every joint's offset turned by its parent, summed along the path from the root)."""
        m = _matrix(g_rot[:, self._parent0])  # (N, J, 3, 3)
        step = np.einsum("njab,jb->nja", m, self.skeleton.offsets)
        step[:, self._root_joints] = 0.0
        step[:, self.root_joint] = root
        return np.einsum("jk,nkd->njd", self._ancestors, step)

    def _locals(self, g_rot):
        local = quat.multiply(quat.conjugate(g_rot[:, self._parent0]), g_rot)
        local[:, self._root_joints] = g_rot[:, self._root_joints]
        return quat.normalize(local)

    def _ik_step(self, g_rot, g_pos) -> bool:
        """Foot locking: update the lock state and bend the legs in g_rot (in place) so that the
        foot ends (toe tips, where the contact detector measures a foot contact) stay where they
        touched down, never below the floor. The feet keep the world rotation the network gave
        them, so a heel still lifts and rolls over the locked toe. A lock the leg cannot hold
        without stretching beyond `max_leg_extension` slides just enough. Returns whether a leg
        changed."""
        s = self.settings
        sides = self._leg_sides
        if not len(sides):
            return False
        upper, middle, end = self._leg_chains.T  # (S,) joint indices per side
        on = self.contacts[:, sides] > s.contact_threshold  # (N, S)
        right = np.zeros((self.n, 3))
        np.sin(self.root_yaw, out=right[:, 0])
        right[:, 1] = -np.cos(self.root_yaw)
        toe = self._foot_ends(g_rot, g_pos)[:, sides]  # (N, S, 3)
        lock_pos = self.lock_pos[:, sides]
        previous = self.lock_weight[:, sides]
        start = on & ~self.locked[:, sides]
        if start.any():  # a new lock starts where the toe is shown (still blending out of an old lock: there)
            shown = toe + (lock_pos - toe) * previous[..., None]
            lock_pos[..., :2] = np.where(start[..., None], shown[..., :2], lock_pos[..., :2])
            lock_pos[..., 2] = np.where(start, np.maximum(toe[..., 2], s.floor), lock_pos[..., 2])
        self.locked[:, sides] = on
        grow = on
        # The lock slides after the network's toe once it is lock_max_offset_m away on the floor.
        offset = lock_pos[..., :2] - toe[..., :2]
        far = np.sqrt(np.add.reduce(offset * offset, axis=-1))
        sliding = grow & (far > s.lock_max_offset_m)
        if sliding.any():  # (no slide: nothing to subtract)
            pull = np.where(sliding, 1.0 - s.lock_max_offset_m / np.maximum(far, 1e-9), 0.0)
            lock_pos[..., :2] -= offset * pull[..., None]
        unlocked = np.where(grow, 0.0, self.unlocked_s[:, sides] + DT)
        self.unlocked_s[:, sides] = unlocked
        # Released: the weight follows the toe's lift (none of the slide back happens on the floor),
        # drops at most at the blend-out rate, and is gone after lock_hold_s.
        lifted = 1.0 - _smoothstep((toe[..., 2] - lock_pos[..., 2]) / s.lock_lift_m)
        release = np.minimum(previous, np.maximum(previous - DT / s.lock_blend_out_s, lifted))
        release = np.minimum(release, _clip(1.0 - unlocked / s.lock_hold_s, 0.0, 1.0))
        # A lock starts where the toe is shown, so it holds at once (no blend in, no jump).
        w = np.where(grow, 1.0, release)
        self.lock_weight[:, sides] = w
        target = toe + (lock_pos - toe) * w[..., None]
        # Letting go, the toe lifts as the network lifts it while it slides back under the leg.
        target[..., 2] = np.maximum(np.where(grow, target[..., 2], np.maximum(target[..., 2], toe[..., 2])), s.floor)
        # Pivoting on the other foot in a spin: this one swings round, lifted off the floor.
        swing = (self.pivot_side[:, None] >= 0) & (self.pivot_side[:, None] != sides[None])
        moving = w > 0
        if swing.any():  # (no swing: no lift to add)
            lift = np.where(swing, (s.spin_swing_lift_m * self.spin_weight * self._pivot_weight)[:, None], 0.0)
            target[..., 2] += lift
            moving |= lift > 0
        active = moving & np.any(np.abs(target - toe) > 1e-6, axis=-1)
        if not active.any():
            self.lock_pos[:, sides] = lock_pos
            return False
        ankle, hip_pos = g_pos[:, end], g_pos[:, upper]
        goal = target - (toe - ankle)
        d = goal - hip_pos
        reach = np.sqrt(np.add.reduce(d * d, axis=-1))
        limit = s.max_leg_extension * self._leg_lengths  # (S,)
        over = (reach > limit) & active.any(axis=0)  # (a leg at rest is left alone)
        if over.any():  # slide the lock horizontally towards the hip, just enough
            flat = np.sqrt(np.sum(d[..., :2] * d[..., :2], axis=-1))
            allowed = np.sqrt(np.maximum(limit ** 2 - d[..., 2] ** 2, 0.0))
            fixed = goal.copy()
            fixed[..., :2] = hip_pos[..., :2] + d[..., :2] * (allowed / np.maximum(flat, 1e-9))[..., None]
            shift = np.where(over[..., None], fixed - goal, 0.0)
            goal = goal + shift
            held = w > 0  # (a foot only lifted for a spin's swing has no lock to move)
            lock_pos += np.where(held[..., None], shift / np.maximum(w, 1e-3)[..., None], 0.0)
        self.lock_pos[:, sides] = lock_pos
        knee, hip = two_bone_ik(hip_pos, g_pos[:, middle], ankle, goal, right[:, None])
        if not active.all():  # a leg at rest keeps its pose
            knee = np.where(active[..., None], knee, quat.identity())
            hip = np.where(active[..., None], hip, quat.identity())
        apply_two_bone(g_rot, upper, middle, knee, hip)
        return True

    def _foot_ends(self, g_rot, g_pos) -> np.ndarray:
        """(N, 2, 3) left and right foot ends: the toe joint's End Site (or the toe / foot joint)."""
        out = np.zeros((self.n, 2, 3))
        j = self._foot_joints
        if len(j):
            out[:, self._foot_sides] = g_pos[:, j] + (_matrix(g_rot[:, j]) @ self._foot_tails)[..., 0]
        return out

    # ---- ball ----
    def palms(self) -> np.ndarray:
        """(N, 2, 3) palm centres (left, right), as the contact detector measures them."""
        out = np.zeros((self.n, 2, 3))
        j = self._palm_joints
        if len(j):
            # (HAND_OFFSET * matrix) @ direction, as before: the same rounding
            offset = (HAND_OFFSET * _matrix(self.g_rot[:, j]) @ self._palm_dirs)[..., 0]
            out[:, self._palm_sides] = self.g_pos[:, j] + offset
        return out

    def _ball(self, ball_out, facing, values):
        s, n = self.settings, self.n
        r = s.ball_radius
        w = ball_out[:, 0]
        net = w > s.ball_weight_min
        safe = np.where(net, w, 1.0)[:, None]
        turned = _to_world(facing, (ball_out[:, 1:7] / safe).reshape(n, 2, 3))  # position and velocity at once
        net_pos, net_vel = turned[:, 0] + self.root_pos, turned[:, 1]
        shoot = np.zeros(n) if values is None else np.asarray(values)[:, 10]
        self.shoot_time = np.where(shoot > 0.5, self.shoot_time + DT, 0.0)
        self.since_release = self.since_release + DT
        palms = self.palms() if self.shared_ball else None  # alone: only a catch needs them
        contact = self.contacts[:, 2:4] > s.contact_threshold
        if self.shared_ball:
            self._shared_ball(net, net_pos, net_vel, palms, contact, facing)
        for i in range(0 if self.shared_ball else n):
            if not self.ball_free[i]:
                height = self.ball_pos[i, 2] - s.floor
                if self.shoot_time[i] > 0 and (self.shoot_time[i] >= s.shot_windup_s or
                                               (height >= s.shot_release_height and self.ball_vel[i, 2] > 0)):
                    self.ball_free[i] = True
                    self.since_release[i] = 0.0
                    self.ball_vel[i] = shot_velocity(self.ball_pos[i], facing[i], s.floor, s.gravity)
                    self.shoot_time[i] = -1e9  # one shot per press
                elif net[i]:
                    self.ball_pos[i], self.ball_vel[i] = net_pos[i], net_vel[i]
                    # Ball-floor snapping: the predicted ball-floor contact pulls the ball to the floor.
                    snap = _smoothstep(self.contacts[i, 4] / s.ball_contact_threshold)
                    self.ball_pos[i, 2] += (s.floor + r - self.ball_pos[i, 2]) * snap
                    continue
                else:  # the network let go of the ball: it drops with its last velocity
                    self.ball_free[i] = True
                    self.since_release[i] = 0.0
            # Free ball: ballistic flight with floor bounces.
            self._ballistic(i)
            if self.since_release[i] >= s.catch_delay_s and net[i]:
                if palms is None:
                    palms = self.palms()
                near = _norm(palms[i] - self.ball_pos[i]) < s.catch_radius
                if np.any(near & contact[i]):
                    self.ball_free[i] = False
                    self.ball_pos[i], self.ball_vel[i] = net_pos[i], net_vel[i]
        self.ball_pos[:, 2] = np.maximum(self.ball_pos[:, 2], s.floor + r)
        self._push_out_of_torso()
        self.ball_hist[:, :PAST] = self.ball_hist[:, 1:]
        self.ball_hist[:, PAST] = self.ball_pos
        self.ball_vel_hist[:, :PAST] = self.ball_vel_hist[:, 1:]
        self.ball_vel_hist[:, PAST] = self.ball_vel

    def _shared_ball(self, net, net_pos, net_vel, palms, contact, facing):
        """One ball for everyone (rows of the ball arrays all equal): the owner's network moves it as
        a character's own ball (shots, drops, ball-floor snapping); a free ball flies and is caught by
        the first character predicting hand contact near it; a stealing palm within the catch radius
        takes it (the ball then goes from that palm to the stealer's network ball over `handover_s`)."""
        s = self.settings
        o = self.owner
        pos, vel = self.ball_pos[0], self.ball_vel[0]
        if o is not None:
            height = pos[2] - s.floor
            if self.shoot_time[o] > 0 and (self.shoot_time[o] >= s.shot_windup_s or
                                           (height >= s.shot_release_height and vel[2] > 0)):
                o = None
                self.since_release[:] = 0.0
                vel[:] = shot_velocity(pos, facing[self.owner], s.floor, s.gravity)
                self.shoot_time[self.owner] = -1e9  # one shot per press
                self._handover_left = 0.0
            elif self._handover_left > 0:  # just stolen: from the stealer's palm to its network's ball
                self._handover_left = max(self._handover_left - DT, 0.0)
                held = palms[o, self.steal_side[o]] + self._handover_offset
                k = _smoothstep(1.0 - self._handover_left / max(s.handover_s, 1e-6)) if net[o] else 0.0
                new = held + ((net_pos[o] if net[o] else held) - held) * k
                vel[:] = (new - pos) / DT
                pos[:] = new
            elif net[o]:
                pos[:], vel[:] = net_pos[o], net_vel[o]
                snap = _smoothstep(self.contacts[o, 4] / s.ball_contact_threshold)
                pos[2] += (s.floor + s.ball_radius - pos[2]) * snap
            else:  # the network let go of the ball: it drops with its last velocity
                o = None
                self.since_release[:] = 0.0
        if o is None:
            self._ballistic(0)
            if self.since_release[0] >= s.catch_delay_s:
                near = _norm(palms - pos)  # (N, 2)
                catching = net & np.any((near < s.catch_radius) & contact, axis=-1)
                if catching.any():  # whoever is nearest of those predicting the catch
                    o = int(np.argmin(np.where(catching, near.min(axis=-1), np.inf)))
                    pos[:], vel[:] = net_pos[o], net_vel[o]
        stealers = (self.steal_weight >= 0.5) & (np.arange(self.n) != (-1 if o is None else o))
        if stealers.any():
            hands = palms[np.arange(self.n), self.steal_side]
            gap = np.where(stealers, _norm(hands - pos), np.inf)
            if gap.min() < s.catch_radius:
                if o is not None:
                    self.steal_block[o] = s.steal_cooldown_s
                o = int(np.argmin(gap))
                self._handover_left = s.handover_s
                self._handover_offset = pos - hands[o]
                self.shoot_time[o] = 0.0
                self.since_release[:] = 1e9
        self.owner = o
        for a in (self.ball_pos, self.ball_vel):
            a[1:] = a[0]
        self.ball_free[:] = o is None

    def _ballistic(self, i):
        s = self.settings
        floor = s.floor + s.ball_radius
        v = self.ball_vel[i]
        v[2] -= s.gravity * DT
        self.ball_pos[i] += v * DT
        if self.ball_pos[i, 2] < floor:
            self.ball_pos[i, 2] = floor + (floor - self.ball_pos[i, 2]) * s.restitution
            if v[2] < 0:
                v[2] = -v[2] * s.restitution
                v[:2] *= 0.9  # a little friction at each bounce
            if abs(v[2]) < 0.5:  # too slow to bounce: it rolls
                v[2] = 0.0
                self.ball_pos[i, 2] = floor
        if self.ball_pos[i, 2] <= floor + 1e-6 and v[2] == 0.0:
            v[:2] *= max(1.0 - 0.8 * DT, 0.0)  # rolling resistance

    def _push_out_of_torso(self):
        if self._neck is None or self.root_in_posture is None:
            return
        a = self.g_pos[:, self.root_joint]
        b = self.g_pos[:, self._neck]
        if not self.shared_ball:
            self.ball_pos[:] = self._out_of_torso(self.ball_pos, a, b, self.root_yaw)
            return
        ball = self.ball_pos[:1].copy()  # the one ball, out of every torso in turn
        for k in range(self.n):
            ball = self._out_of_torso(ball, a[k:k + 1], b[k:k + 1], self.root_yaw[k:k + 1])
        self.ball_pos[:] = ball

    def _out_of_torso(self, ball, a, b, yaw):
        """Balls (M, 3) moved out of the capsules from a to b (M, 3) (the hips to the neck)."""
        s = self.settings
        ab = b - a
        t = _clip(np.add.reduce((ball - a) * ab, axis=-1) / np.maximum(np.add.reduce(ab * ab, axis=-1), 1e-9), 0, 1)
        closest = a + t[:, None] * ab
        d = ball - closest
        dist = _norm(d)
        need = s.torso_radius + s.ball_radius
        inside = dist < need
        if not inside.any():
            return ball
        # On the axis itself: out of the front of the body, square to the axis.
        fwd = np.concatenate([_yaw_vec(yaw), np.zeros((len(yaw), 1))], axis=-1)
        axis = _unit(ab)
        fwd = _unit(fwd - np.sum(fwd * axis, axis=-1, keepdims=True) * axis)
        direction = np.where((dist > 1e-6)[:, None], d / np.maximum(dist, 1e-9)[:, None], fwd)
        out = np.array(ball)
        out[inside] = closest[inside] + direction[inside] * need
        return out

    # ---- results ----
    def foot_ends(self) -> np.ndarray:
        """(N, 2, 3) left and right foot ends (toe tips) of the current pose."""
        return self._foot_ends(self.g_rot, self.g_pos)

    def results(self) -> list[StepResult]:
        facing = _yaw_vec(self.root_yaw)
        feet = self.foot_ends()
        has_ball = self.has_ball
        out = []
        for i in range(self.n):
            out.append(StepResult(
                rotations=self.local_rot[i].copy(), root_translation=self.root_translation[i].copy(),
                positions=self.g_pos[i].copy(), ball=self.ball_pos[i].copy(), ball_free=bool(self.ball_free[i]),
                contacts=self.contacts[i].copy(), phases=self.phase_future[i, 0].copy(),
                actions=self.actions[i].copy(), root=self.root_pos[i].copy(), facing=facing[i].copy(),
                trajectory=self.traj[i, KEY_SAMPLES, 0:2].copy(), velocity=self.traj[i, NOW, 4:6].copy(),
                feet=feet[i], frame=self.frame, has_ball=bool(has_ball[i]),
                owner=self.owner if self.shared_ball else (i if has_ball[i] else None),
                recoveries=int(self.recoveries[i])))
        return out


def _smoothstep(x):
    x = _clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _interpolate_keys(keys: np.ndarray, step: int) -> np.ndarray:
    """(N, K, ...) values at every `step`-th sample -> (N, (K - 1) * step + 1, ...) linearly between."""
    k = keys.shape[1]
    if k == 1:
        return np.repeat(keys, 1, axis=1)  # one key: one sample
    lo, hi, frac = _key_weights(k, step, keys.ndim)
    return keys[:, lo] + (keys[:, hi] - keys[:, lo]) * frac


@functools.lru_cache(maxsize=32)
def _key_weights(k: int, step: int, ndim: int):
    """`_interpolate_keys`' sample indices and fractions (they only depend on the sizes), read-only."""
    t = np.arange((k - 1) * step + 1) / step
    lo = np.minimum(np.floor(t).astype(int), k - 2)
    frac = (t - lo).reshape((1, -1) + (1,) * (ndim - 2))
    out = (lo, lo + 1, frac)
    for a in out:
        a.flags.writeable = False
    return out


# -- measurements -----------------------------------------------------------------------------------------

def foot_skating(toes: np.ndarray, fps: float = FPS, floor: float = 0.0, height: float = 0.025) -> float:
    """Foot skating (lmp.md section 11) of foot-end tracks (F, feet, 3): the mean over frames of the
    summed horizontal foot speed x clamp(2 - 2^(h / H), 0, 1), H = 2.5 cm; in m/s."""
    h = toes[..., 2] - floor
    speed = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * fps
    weight = np.clip(2.0 - 2.0 ** (h[1:] / height), 0.0, 1.0)
    return float((speed * weight).sum(axis=1).mean()) if len(speed) else 0.0


__all__ = ["Controller", "ControllerSettings", "StepResult", "Runtime", "control_values", "CONTROL_CHANNELS",
           "rotations_from_axes", "skeleton_for_bundle", "shot_velocity", "foot_skating"]


# The movements of `responsiveness`: (controls before, controls after the change at 2 s, kind).
RESPONSE_MOVES = {
    "forward": ({}, {"move_x": 1.0}, "velocity"),
    "backward": ({}, {"move_x": -1.0}, "velocity"),
    "sidestep": ({}, {"move_y": 1.0}, "velocity"),
    "turn": ({"move_x": 0.5}, {"move_x": 0.5, "turn": 1.0 / 3.0}, "facing"),
    "stop": ({"move_x": 1.0}, {}, "stop"),
}


def responsiveness(bundle, skeleton=None, settings: ControllerSettings | None = None, moves=None,
                   before_s: float = 2.0, after_s: float = 3.0, turn_deg: float = 90.0) -> dict:
    """Step responses per movement (lmp.md section 11: time to reach the target speed / facing).

    Each movement runs `before_s` with its first controls, then switches. Velocity moves: the
    target is the stick's velocity in the heading frame; `t90_target` is the time until the root's
    velocity along the target direction (0.2 s average) reaches 90 % of the target speed, `t90` the
    time to 90 % of its own final value (the mean over the last second), `final` that value and
    `drift_deg` how far the facing wandered. Turn: turn = 1/3 (120 degrees per second) for
    `turn_deg` of heading; `t90` is the time until the facing has turned 90 % of it, `lag` what
    that is after the heading got there. Stop: `t90` is the time until the speed is below 10 % of
    the speed before the stop.
    """
    settings = settings or ControllerSettings()
    skeleton = skeleton if skeleton is not None else skeleton_for_bundle(bundle)
    out = {}
    for name in moves or RESPONSE_MOVES:
        before, after, kind = RESPONSE_MOVES[name]
        controller = Controller(bundle, skeleton, settings=settings, positions=[[0.0, 0.0, 0.0]])
        turn_s = math.radians(turn_deg) / (settings.turn_rate * abs(after.get("turn", 1.0) or 1.0))
        frames_before, frames = int(before_s * FPS), int((before_s + after_s) * FPS)
        roots, yaws = [], []
        for f in range(frames):
            t = f / FPS - before_s
            controls = dict(before if t < 0 else after)
            if kind == "facing" and t >= turn_s:
                controls["turn"] = 0.0
            result = controller.step(DT, controls)[0]
            roots.append(result.root[:2])
            yaws.append(math.atan2(result.facing[1], result.facing[0]))
        roots, yaws = np.array(roots), np.unwrap(np.array(yaws))
        velocity = np.gradient(roots, axis=0) * FPS
        kernel = np.ones(6) / 6
        smooth = np.stack([np.convolve(velocity[:, k], kernel, mode="same") for k in range(2)], axis=-1)
        after_part = slice(frames_before, frames)
        times = np.arange(frames - frames_before) / FPS
        if kind == "velocity":
            stick = np.array([after.get("move_x", 0.0), after.get("move_y", 0.0)])
            speed = float(np.linalg.norm(stick)) * settings.walk_speed
            heading = yaws[frames_before]
            direction = np.array([math.cos(heading), math.sin(heading)])
            direction = np.array([direction[0] * stick[0] - direction[1] * stick[1],
                                  direction[1] * stick[0] + direction[0] * stick[1]]) / max(np.linalg.norm(stick), 1e-9)
            along = smooth[after_part] @ direction
            final = float(along[-int(FPS):].mean())
            out[name] = {"target": speed, "final": final,
                         "t90_target": _first_time(times, along >= 0.9 * speed),
                         "t90": _first_time(times, along >= 0.9 * final) if final > 0 else None,
                         "drift_deg": float(np.degrees(np.abs(yaws[after_part] - yaws[frames_before]).max()))}
        elif kind == "facing":
            turned = np.degrees(yaws[after_part] - yaws[frames_before])
            t90 = _first_time(times, turned >= 0.9 * turn_deg)
            out[name] = {"target": turn_deg, "final": float(turned[-1]), "t90": t90,
                         "lag": None if t90 is None else max(t90 - 0.9 * turn_s, 0.0)}
        else:
            speed = np.linalg.norm(smooth, axis=-1)
            start = float(speed[frames_before - int(FPS / 2):frames_before].mean())
            out[name] = {"target": 0.0, "start": start, "final": float(speed[-int(FPS):].mean()),
                         "t90": _first_time(times, speed[after_part] <= 0.1 * start)}
    return out


def _first_time(times, mask):
    hits = np.flatnonzero(mask)
    return None if len(hits) == 0 else float(times[hits[0]])
