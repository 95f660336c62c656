"""The numpy forward pass of a model bundle: gating network + blended experts, batched over characters.

The same maths as `training/model.py` in eval mode (no dropout):
    w = softmax(elu(elu(g W0 + b0) W1 + b1) W2 + b2)                     gating, (B, K)
    h = elu(sum_k w_k (x W_k + b_k))  ...  = x blended by W = sum_k w_k W_k   motion, (B, out)
Inputs and outputs are normalised with the bundle's norms (`normalise_*`, `denormalise_outputs`).
"""
from __future__ import annotations

import numpy as np

from .bundle import Bundle

def elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def gating(bundle: Bundle, g_norm: np.ndarray) -> np.ndarray:
    """(B, gating_size) normalised phase inputs -> (B, K) expert weights."""
    h = np.asarray(g_norm, dtype=np.float32)
    layers = bundle.layers("gating")
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = elu(h)
    return softmax(h)


def blended_layer(x: np.ndarray, weights: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_k weights[:, k] * (x @ w[k] + b[k]) for x (B, in), weights (B, K), w (K, in, out), b (K, out)."""
    # x through every expert at once: matmul broadcasts x (B, in) over w (K, in, out) as K BLAS
    # products on the stored matrices (no copy); then one einsum mixes the K results. Measured on
    # 2 cores, 734 -> 512, 8 experts: 1.0 ms for 1 row, 13 ms for 64 rows, where blending the weights
    # per row first costs 1.8 ms / 640 ms and a single 3-operand einsum 17 ms / 15 ms.
    every = np.matmul(x, w)  # (K, B, out)
    return np.einsum("bk,kbo->bo", weights, every) + weights @ b


def forward(bundle: Bundle, x_norm: np.ndarray, g_norm: np.ndarray) -> np.ndarray:
    """(B, input_size), (B, gating_size) normalised -> (B, output_size) normalised outputs."""
    x = np.asarray(x_norm, dtype=np.float32)
    single = x.ndim == 1
    if single:
        x, g_norm = x[None], np.asarray(g_norm)[None]
    weights = gating(bundle, g_norm).astype(np.float32)
    layers = bundle.layers("motion")
    for i, (w, b) in enumerate(layers):
        x = blended_layer(x, weights, w, b)
        if i < len(layers) - 1:
            x = elu(x)
    return x[0] if single else x


# -- normalisation --------------------------------------------------------------------------------

def normalise_inputs(bundle: Bundle, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = bundle.weights
    return ((x - n["norm.x_mean"]) / n["norm.x_std"]).astype(np.float32), \
           ((g - n["norm.g_mean"]) / n["norm.g_std"]).astype(np.float32)


def denormalise_outputs(bundle: Bundle, y_norm: np.ndarray) -> np.ndarray:
    n = bundle.weights
    return y_norm * n["norm.y_std"] + n["norm.y_mean"]


# -- the generative control model (lmp.md section 8) ------------------------------------------------

def _mlp(bundle: Bundle, prefix: str, h: np.ndarray) -> np.ndarray:
    layers = bundle.layers(prefix)
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def control_encode(bundle: Bundle, control_norm: np.ndarray) -> np.ndarray:
    """Normalised control block (B, 221) -> latent (B, latent)."""
    return _mlp(bundle, "control.encoder", np.asarray(control_norm, dtype=np.float32))


def control_decode(bundle: Bundle, latent: np.ndarray) -> np.ndarray:
    """Latent (B, latent) -> normalised control block (B, 221)."""
    return _mlp(bundle, "control.decoder", np.asarray(latent, dtype=np.float32))
