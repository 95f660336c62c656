"""The bundle's network in numpy: gating + blended experts, batched over characters, and the
control autoencoder of the styles.

Two forms of the same maths as `training/model.py` in eval mode (no dropout):
    w = softmax(elu(elu(g W0 + b0) W1 + b1) W2 + b2)                     gating, (B, K)
    h = elu(sum_k w_k (x W_k + b_k))  ...                                 motion, (B, out)
`Runtime` is the fast one the controller runs (the experts side by side in one matrix per layer,
buffers kept per batch size); `forward` is the plain reference written as the formula, which the
tests hold both torch and `Runtime` to. Inputs and outputs are normalised with the bundle's norms.
"""
from __future__ import annotations

import numpy as np

from ..bundle import Bundle
from . import gating as arch


class Runtime:
    """The bundle's network as numpy matrices laid out for a batch of characters.

    Each motion layer keeps its K experts side by side, each with its bias as one more input
    column: W_cat = [W_1^T b_1 | .. | W_K^T b_K], shape (out, K * (in + 1)). A frame builds, per
    character n, the Khatri-Rao vector z_n = w_n (x) [h_n, 1] = [w_n1 h_n, w_n1, .., w_nK h_n, w_nK]
    (the gating weights times the layer input and a 1) and runs one matrix product per layer for the
    whole batch, y_n = sum_k w_nk (W_k^T h_n + b_k) = W_cat z_n: the same maths as
    `forward` below and torch's `ExpertLinear`, exactly (no approximation), with the expert
    mixing and the bias inside the product. One character is one matrix-vector product per layer
    (all the expert weights read once: memory-bound); B characters one (out, K*(in+1)) x
    (K*(in+1), B) product, which reads the weights once however many characters there are.

    `forward` reuses buffers kept per batch size (one Runtime per thread); what it returns is new.
    """

    def __init__(self, bundle: Bundle):
        self.bundle = bundle
        # what gives the expert weights (gating.py): lmp and mann a gating network (on the phases, on
        # motion-input columns), pfnn the phase function of one global phase, mlp one expert
        self.architecture = arch.architecture_of(bundle.metadata)
        self.mann_columns = arch.mann_columns(bundle.layout) if self.architecture == "mann" else None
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
                elu_into(out[:, :-1], out[:, :-1], scratch)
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

    def expert_weights(self, g_norm: np.ndarray, x_norm: np.ndarray | None = None) -> np.ndarray:
        """(B, gating) normalised -> (B, K) expert weights, float32 (a mann network reads x_norm)."""
        g_norm = np.asarray(g_norm, dtype=np.float32)
        if self.architecture == "lmp":
            return self._gate(g_norm, self._workspace(len(g_norm))).copy()
        return self._weights(x_norm, g_norm, self._workspace(len(g_norm))).copy()

    def _weights(self, x_norm, g_norm, work: "_Workspace") -> np.ndarray:
        """(B, K) expert weights of this architecture (lmp: `_gate` on the phases)."""
        if self.architecture == "lmp":
            return self._gate(g_norm, work)
        if self.architecture == "mann":
            return self._gate(np.asarray(x_norm, dtype=np.float32)[:, self.mann_columns], work)
        return arch.fixed_weights(self.architecture, self.bundle.layout, np.asarray(g_norm) * self.g_std + self.g_mean)

    def forward(self, x_norm: np.ndarray, g_norm: np.ndarray) -> np.ndarray:
        """(B, inputs), (B, gating) normalised -> (B, outputs) normalised, float32."""
        rows = len(x_norm)
        work = self._workspace(rows)
        weights = self._weights(x_norm, g_norm, work)  # (B, K)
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
            elu_into(y, h[:, :-1], work.scratch[i])  # [elu(y), 1], contiguous for the next einsum

    def normalise(self, x: np.ndarray, g: np.ndarray):
        return ((x - self.x_mean) / self.x_std).astype(np.float32), ((g - self.g_mean) / self.g_std).astype(np.float32)

    def denormalise(self, y_norm: np.ndarray) -> np.ndarray:
        return y_norm * self.y_std + self.y_mean

    def encode(self, c: np.ndarray) -> np.ndarray:
        return relu_mlp(self.encoder, c)

    def decode(self, z: np.ndarray) -> np.ndarray:
        return relu_mlp(self.decoder, z)


class _Workspace:
    """`Runtime.forward`'s buffers for one batch size, so a frame allocates only its result."""

    def __init__(self, runtime: Runtime, rows: int):
        def ones_column(size):  # (rows, size + 1) with a last column of ones (the bias input)
            a = np.empty((rows, size + 1), np.float32)
            a[:, -1] = 1.0
            return a

        self.gating_in = ones_column(runtime.gating[0].shape[0] - 1) if runtime.gating else None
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


def elu_into(x, out, scratch):
    """out = ELU(x) = max(x, expm1(min(x, 0))): bit for bit np.where(x > 0, x, expm1(x)) (checked
    for every negative float32; expm1(x) >= x), in three passes; out and scratch are x's shape
    (out may be x)."""
    np.minimum(x, 0, out=scratch)
    np.expm1(scratch, out=scratch)
    return np.maximum(x, scratch, out=out)


def relu_mlp(layers, h):
    h = np.asarray(h, dtype=np.float32)
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0)
    return h



# -- the reference forward pass (the formula, for tests and tools) ------------------------------------

def elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def gating(bundle: Bundle, g_norm: np.ndarray) -> np.ndarray:
    """(B, gating inputs) normalised -> (B, K) softmax weights of the bundle's gating network (lmp:
    the phase inputs; mann: its motion-input columns; `expert_weights` picks them)."""
    h = np.asarray(g_norm, dtype=np.float32)
    layers = bundle.layers("gating")
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = elu(h)
    return softmax(h)


def blended_layer(x: np.ndarray, weights: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_k weights[:, k] * (x @ w[k] + b[k]) for x (B, in), weights (B, K), w (K, in, out), b (K, out)."""
    every = np.matmul(x, w)  # (K, B, out): x through every expert at once
    return np.einsum("bk,kbo->bo", weights, every) + weights @ b


def expert_weights(bundle: Bundle, x_norm: np.ndarray, g_norm: np.ndarray) -> np.ndarray:
    """(B, K) expert weights of the bundle's architecture (gating.py) for normalised (B, in), (B, gating)."""
    architecture = arch.architecture_of(bundle.metadata)
    if architecture == "lmp":
        return gating(bundle, g_norm).astype(np.float32)
    if architecture == "mann":
        return gating(bundle, np.asarray(x_norm, dtype=np.float32)[:, arch.mann_columns(bundle.layout)]).astype(np.float32)
    n = bundle.weights
    return arch.fixed_weights(architecture, bundle.layout, np.asarray(g_norm) * n["norm.g_std"] + n["norm.g_mean"])


def forward(bundle: Bundle, x_norm: np.ndarray, g_norm: np.ndarray) -> np.ndarray:
    """(B, input_size), (B, gating_size) normalised -> (B, output_size) normalised outputs."""
    x = np.asarray(x_norm, dtype=np.float32)
    single = x.ndim == 1
    if single:
        x, g_norm = x[None], np.asarray(g_norm)[None]
    weights = expert_weights(bundle, x, g_norm)
    layers = bundle.layers("motion")
    for i, (w, b) in enumerate(layers):
        x = blended_layer(x, weights, w, b)
        if i < len(layers) - 1:
            x = elu(x)
    return x[0] if single else x


def normalise_inputs(bundle: Bundle, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = bundle.weights
    return ((x - n["norm.x_mean"]) / n["norm.x_std"]).astype(np.float32), \
           ((g - n["norm.g_mean"]) / n["norm.g_std"]).astype(np.float32)


def denormalise_outputs(bundle: Bundle, y_norm: np.ndarray) -> np.ndarray:
    n = bundle.weights
    return y_norm * n["norm.y_std"] + n["norm.y_mean"]


def control_encode(bundle: Bundle, control_norm: np.ndarray) -> np.ndarray:
    """Normalised control block (B, 221) -> latent (B, latent) (lmp.md section 8)."""
    return relu_mlp(bundle.layers("control.encoder"), control_norm)


def control_decode(bundle: Bundle, latent: np.ndarray) -> np.ndarray:
    """Latent (B, latent) -> normalised control block (B, 221)."""
    return relu_mlp(bundle.layers("control.decoder"), latent)
