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
from addon.core.features import FeatureLayout
from addon.core.runtime import gating as arch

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
    metadata = bundle_metadata(data.layout, config, data, model, autoencoder, training)
    return save_bundle(path, weights, metadata, float16=float16)
