"""What drives the blending of the experts, per architecture (numpy; `training/model.py` mirrors it).

Every architecture runs the same motion network: input -> hidden -> hidden -> output, each layer a
blend of K experts, y = sum_k w_k (x W_k + b_k). They differ only in where the K weights w come from:

- `lmp` (the default; Starke et al. 2020): a gating network on the 130 local phase values
  (13 keys x 5 contact bones x 2), softmax over K experts.
- `mann` (Zhang et al. 2018, "Mode-Adaptive Neural Networks"): the same gating network on columns
  of the normalised *motion input*, no phases: the two feet's contact values at the 7 past-to-now
  keys (14) and the trajectory velocity at the 13 keys (26; the future keys are the commanded
  velocity): 40 values, `mann_columns`.
- `pfnn` (Holden et al. 2017, "Phase-Functioned Neural Networks"): one global phase phi in [0, 1)
  and PFNN's cyclic phase function: 4 control experts blended by the Catmull-Rom weights of phi
  (`catmull_rom_weights`; no learned gating). The global phase is the angle of the left foot's
  local phase vector minus the right foot's at the current key (`global_phase`): the local phases
  are sinusoids fitted to the contact signals, so that angle runs once per left-right step cycle,
  the PFNN gait phase, and using both feet (which run about half a cycle apart) averages their
  fits. It advances at run time through the same predicted phase updates as the LMP phases (the
  controller advances the foot phases; the global phase is read from them each frame).
- `mlp`: one expert, w = 1: a plain MLP of the same sizes.

The bundle names its architecture in `metadata["network"]["architecture"]` (none: `lmp`, the
bundles made before the baselines).
"""
from __future__ import annotations

import numpy as np

from ..features import BALL_KEYS, CONTROL_FIELDS, CONTROL_PER_KEY, KEYS, PAST_KEYS, PHASE_PER_BONE, FeatureLayout, \
    field_slice

ARCHITECTURES = ("lmp", "mann", "pfnn", "mlp")
DEFAULT_ARCHITECTURE = "lmp"
PFNN_CONTROL_POINTS = 4  # PFNN's cyclic Catmull-Rom spline over 4 weight sets
FOOT_BONES = ("left_foot", "right_foot")


def architecture_of(metadata: dict) -> str:
    """The architecture a bundle's metadata names (`lmp` when it names none)."""
    network = (metadata or {}).get("network") or {}
    return network.get("architecture") or DEFAULT_ARCHITECTURE


def uses_gating_network(architecture: str) -> bool:
    return architecture in ("lmp", "mann")


def experts_of(architecture: str, experts: int) -> int:
    """Experts of the motion network: the configured K for lmp / mann, 4 for pfnn, 1 for mlp."""
    return {"pfnn": PFNN_CONTROL_POINTS, "mlp": 1}.get(architecture, int(experts))


def _feet(layout: FeatureLayout) -> list[int]:
    missing = [b for b in FOOT_BONES if b not in layout.contact_bones]
    if missing:
        raise ValueError(f"the layout has no contact bone {', '.join(missing)}")
    return [layout.contact_bones.index(b) for b in FOOT_BONES]


def mann_columns(layout: FeatureLayout) -> np.ndarray:
    """Motion-input columns the MANN gating network reads: foot contacts (7 keys x 2 feet, key-major)
    then trajectory velocity (13 keys x 2)."""
    contacts, feet = layout.input("contacts").start, _feet(layout)
    cols = [contacts + key * len(layout.contact_bones) + f for key in range(BALL_KEYS) for f in feet]
    control, velocity = layout.input("control").start, field_slice(CONTROL_FIELDS, "velocity")
    cols += [control + key * CONTROL_PER_KEY + c for key in range(KEYS) for c in range(velocity.start, velocity.stop)]
    return np.array(cols, dtype=np.int64)


def gating_input_size(architecture: str, layout: FeatureLayout) -> int:
    """Inputs of the gating network (0: the architecture has none)."""
    if architecture == "lmp":
        return layout.gating_size
    if architecture == "mann":
        return len(mann_columns(layout))
    return 0


def pfnn_phase_columns(layout: FeatureLayout) -> np.ndarray:
    """Gating-block columns (2, 2) of the left and the right foot's phase vector at the current key."""
    start, contacts = layout.gate().start, len(layout.contact_bones)
    return np.array([[start + (PAST_KEYS * contacts + f) * PHASE_PER_BONE + j for j in range(PHASE_PER_BONE)]
                     for f in _feet(layout)], dtype=np.int64)


def global_phase(g: np.ndarray, layout: FeatureLayout) -> np.ndarray:
    """(B, gating) raw (de-normalised) phase inputs -> (B,) global phase in [0, 1): the angle of
    left foot's phase vector - right foot's, at the current key (0 when both are zero)."""
    cols = pfnn_phase_columns(layout)
    g = np.asarray(g)
    v = g[:, cols[0]] - g[:, cols[1]]  # (B, 2): amplitude * (sin, cos)
    return np.mod(np.arctan2(v[:, 0], v[:, 1]) / (2 * np.pi), 1.0)


def catmull_rom_weights(phase: np.ndarray, points: int = PFNN_CONTROL_POINTS) -> np.ndarray:
    """(B,) phases in [0, 1) -> (B, points) weights of PFNN's cyclic Catmull-Rom spline: with
    p = points * phase, k = floor(p), t = p - k, control points k-1, k, k+1, k+2 (mod points) get
    (-t/2 + t^2 - t^3/2, 1 - 5t^2/2 + 3t^3/2, t/2 + 2t^2 - 3t^3/2, -t^2/2 + t^3/2) (they sum to 1)."""
    p = np.mod(np.asarray(phase, dtype=np.float64), 1.0) * points
    k = np.minimum(np.floor(p).astype(np.int64), points - 1)
    t = p - k
    t2, t3 = t * t, t * t * t
    basis = np.stack([-0.5 * t + t2 - 0.5 * t3, 1.0 - 2.5 * t2 + 1.5 * t3,
                      0.5 * t + 2.0 * t2 - 1.5 * t3, -0.5 * t2 + 0.5 * t3], axis=-1)
    out = np.zeros((len(p), points))
    rows = np.arange(len(p))
    for i in range(4):
        np.add.at(out, (rows, (k + i - 1) % points), basis[:, i])
    return out


def fixed_weights(architecture: str, layout: FeatureLayout, g_raw: np.ndarray) -> np.ndarray:
    """(B, K) expert weights of the architectures without a gating network (pfnn, mlp), float32."""
    if architecture == "pfnn":
        return catmull_rom_weights(global_phase(g_raw, layout)).astype(np.float32)
    if architecture == "mlp":
        return np.ones((len(g_raw), 1), np.float32)
    raise ValueError(f"{architecture} has a gating network")
