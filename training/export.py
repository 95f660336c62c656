"""Torch models -> model bundle (`addon.core.bundle`), read by the numpy runtime without torch.

Names: gating.{i}.weight (in, out), gating.{i}.bias; motion.{i}.weight (K, in, out), motion.{i}.bias
(K, out); control.encoder.{i} / control.decoder.{i} (the autoencoder's Dense layers, in order);
norm.* and control.latent_mean / control.latent_std. Every weight is stored for y = x @ W + b.
"""
from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
import torch

from addon.core.bundle import save_bundle
from addon.core.features import PAST_KEYS, FeatureLayout
from addon.core.runtime import gating as arch
from addon.core.runtime.encode import CONTROL, Encoder, ball_weight

from .config import TrainConfig
from .data import Dataset
from .model import ControlAutoencoder, Dense, MixtureOfExperts


def courtside_version() -> str:
    try:
        from importlib.metadata import version

        return version("courtside")
    except Exception:
        pass
    try:
        import tomllib

        manifest = Path(__file__).resolve().parents[1] / "blender_manifest.toml"
        return tomllib.loads(manifest.read_text(encoding="utf-8"))["version"]
    except Exception:
        return "unknown"


def _numpy(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float32).numpy().copy()


def model_weights(model: MixtureOfExperts) -> dict:
    """Gating layers (lmp, mann; pfnn and mlp have none) and the motion experts."""
    weights = {}
    for i, layer in enumerate(getattr(model.gating, "layers", None) or []):
        weights[f"gating.{i}.weight"] = _numpy(layer.weight.t())
        weights[f"gating.{i}.bias"] = _numpy(layer.bias)
    for i, layer in enumerate(model.motion.layers):
        weights[f"motion.{i}.weight"] = _numpy(layer.expert_weights())
        weights[f"motion.{i}.bias"] = _numpy(layer.bias)
    return weights


def control_weights(autoencoder: ControlAutoencoder) -> dict:
    weights = {}
    for part in ("encoder", "decoder"):
        dense = [m for m in getattr(autoencoder, part) if isinstance(m, Dense)]
        for i, layer in enumerate(dense):
            weights[f"control.{part}.{i}.weight"] = _numpy(layer.weight.t())
            weights[f"control.{part}.{i}.bias"] = _numpy(layer.bias)
    return weights


@torch.no_grad()
def latent_statistics(autoencoder: ControlAutoencoder, control_norm: np.ndarray, chunk: int = 8192):
    """Per-dimension mean and std of the latent code over the (normalised) control rows, eval mode."""
    autoencoder.eval()
    device = next(autoencoder.parameters()).device
    total, total_sq, count = None, None, 0
    for start in range(0, len(control_norm), chunk):
        z = autoencoder.encoder(torch.as_tensor(control_norm[start:start + chunk], device=device)).double()
        s, sq = z.sum(0), (z * z).sum(0)
        total, total_sq = (s, sq) if total is None else (total + s, total_sq + sq)
        count += len(z)
    mean = total / count
    std = (total_sq / count - mean * mean).clamp_min(0).sqrt()
    return mean.float().cpu().numpy(), std.float().cpu().numpy()


# The start frame (`start_row`): a standing dribble with one hand on the ball near the top of a bounce.
START_BALL_WEIGHT = 0.5  # the ball under control now
START_CONTACT = 0.5  # a hand contact on
START_SPEED = 0.4  # m/s, the root's velocity now: standing
START_BALL_SPEED_Z = 1.0  # m/s: near the top of the bounce
START_BALL_HEIGHT = 0.7  # m above the floor


def start_row(data: Dataset) -> int:
    """The training row the runtime starts a character from (bundle `start.x` / `start.g`): of the
    standing one-hand dribbles at the top of a bounce (else of the standing rows, else of all), the
    one whose posture is nearest the mean. The mean input row itself, which the runtime used before,
    is no frame of any clip: its hands sit either side of the ball and the network has to break the
    tie; some networks never do and leave the ball on the floor."""
    layout, n = data.layout, data.rows
    # the runtime's own reader, in each row's root frame (facing +x, origin on the floor)
    keys = Encoder(layout).read_inputs(data.X, data.G, np.tile([1.0, 0.0], (n, 1)), np.zeros((n, 3)))
    ball, control = keys.ball_position[:, -1], keys.control[:, PAST_KEYS]  # the keys now
    w = np.where(keys.ball_known[:, -1], ball_weight(ball[:, :2], 0.0), 0.0)  # (the root is the origin)
    hands = [layout.contact_bones.index(h) for h in ("left_hand", "right_hand") if h in layout.contact_bones]
    one_hand = (keys.contacts[:, -1, hands] > START_CONTACT).sum(axis=1) == 1
    standing = np.linalg.norm(control[:, CONTROL.velocity], axis=1) < START_SPEED
    top = (np.abs(keys.ball_velocity[:, -1, 2]) < START_BALL_SPEED_Z) & (ball[:, 2] > START_BALL_HEIGHT)
    training = ~data.validation
    dribble = (w > START_BALL_WEIGHT) & one_hand & top
    for pick in (training & standing & dribble, training & standing, training):
        rows = np.flatnonzero(pick)
        if len(rows):
            break
    posture = layout.input("posture")
    spread = np.linalg.norm((data.X[rows, posture] - data.x_mean[posture]) / data.x_std[posture], axis=1)
    return int(rows[np.argmin(spread)])


def start_frame(data: Dataset) -> tuple[dict, dict]:
    """The bundle arrays (`start.x`, `start.g`: the start row's raw inputs) and metadata of the start
    frame (`start_row`), for the exporter and `training.start_frame`."""
    row = start_row(data)
    arrays = {"start.x": data.X[row].astype(np.float32), "start.g": data.G[row].astype(np.float32)}
    return arrays, start_metadata(data, row)


def start_metadata(data: Dataset, row: int) -> dict:
    """Where the start row comes from: the clip, mirrored or not, and its frame at 30 Hz."""
    for v in data.meta.get("variants", []):
        lo, hi = v.get("rows", (0, 0))
        if lo <= row < hi:
            return {"row": row, "clip": v.get("clip"), "mirrored": v.get("mirrored"), "shift": v.get("shift"),
                    "frame": row - lo}
    return {"row": row}


def bundle_metadata(layout: FeatureLayout, config: TrainConfig, data: Dataset, model: MixtureOfExperts,
                    autoencoder: ControlAutoencoder | None, training: dict | None = None) -> dict:
    skeleton = dict(data.meta.get("skeleton") or {})
    skeleton.setdefault("names", list(layout.posture_bones))
    skeleton.setdefault("roles", {})
    architecture = getattr(config, "architecture", arch.DEFAULT_ARCHITECTURE)
    network = {"architecture": architecture, "experts": arch.experts_of(architecture, config.experts),
               "hidden": list(config.hidden), "gating_hidden": list(config.gating_hidden), "activation": "elu",
               "gating_output": "softmax",
               "weights": "y = x @ W + b; motion W is (K, in, out), blended by the gating weights",
               "gating_input": {"lmp": "the local phases (gating block 'phases')",
                                "mann": "motion input columns: foot contacts (7 keys x 2), trajectory velocity "
                                        "(13 keys x 2), normalised (addon.core.runtime.gating.mann_columns)",
                                "pfnn": "no gating network: Catmull-Rom weights of 4 experts on the global phase "
                                        "angle(left foot - right foot phase vector, current key)",
                                "mlp": "no gating network: one expert"}[architecture]}
    if not arch.uses_gating_network(architecture):
        network["gating_hidden"], network["gating_output"] = [], "catmull-rom" if architecture == "pfnn" else "one"
    return {
        "layout": layout.to_json(),
        "skeleton": skeleton,
        "network": network,
        "control_model": None if autoencoder is None else {
            "hidden": config.control_hidden, "latent": config.control_latent, "activation": "relu",
            "columns": "layout input block 'control', normalised with norm.x_mean / norm.x_std"},
        "config": config.to_json(),
        "dataset": {"hash": data.hash, "rows": data.rows, "path": str(data.path) if data.path else None,
                    "clips": [src.get("file") if isinstance(src, dict) else str(src)
                              for src in data.meta.get("sources", [])],
                    "validation_clips": data.meta.get("validation_clips", [])},
        "training": training or {},
        "versions": {"courtside": courtside_version(), "torch": torch.__version__, "numpy": np.__version__,
                     "python": platform.python_version()},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def export_bundle(path, model: MixtureOfExperts, data: Dataset, config: TrainConfig,
                  autoencoder: ControlAutoencoder | None = None, training: dict | None = None,
                  float16: bool = False) -> int:
    """Write the bundle; returns its size in bytes."""
    weights = model_weights(model)
    weights.update({f"norm.{k}": v for k, v in data.norms().items()})
    if autoencoder is not None:
        weights.update(control_weights(autoencoder))
        control = data.layout.input("control")
        rows = data.training_rows()
        c = ((data.X[rows, control] - data.x_mean[control]) / data.x_std[control]).astype(np.float32)
        weights["control.latent_mean"], weights["control.latent_std"] = latent_statistics(autoencoder, c)
    start, start_meta = start_frame(data)
    weights.update(start)
    metadata = bundle_metadata(data.layout, config, data, model, autoencoder, training)
    metadata["start"] = start_meta
    return save_bundle(path, weights, metadata, float16=float16)
