"""The networks (lmp.md sections 7 and 8), in one file.

Motion model: a gating network maps the phase vectors to K expert weights w (softmax); every layer
of the motion network blends its K experts, W = sum_k w_k W_k and b = sum_k w_k b_k. Applied to an
input x that is y = sum_k w_k (x W_k + b_k), which is computed by running x through all K experts in
one matrix product and mixing the K results (no per-sample loop, no per-sample weight matrices).

Control model: an autoencoder over the 221 control values with a discriminator (a GAN-regularised
autoencoder); at run time noise in its latent space makes variations of the control signal.

Also here: `advance_phases`, the torch twin of `addon.core.features.advance_phases`, and
`feedback_gating`, which builds the next frame's gating input from the previous prediction (the
paper's teacher forcing of the phases).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from addon.core.features import KEYS, PAST_KEYS, PHASE_BLEND, PHASE_KEYS, FeatureLayout
from addon.core.runtime import gating as arch


def uniform_init_(weight: torch.Tensor, fan_in: int, fan_out: int) -> None:
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    with torch.no_grad():
        weight.uniform_(-bound, bound)


class Dense(nn.Linear):
    """nn.Linear with the reference initialisation: uniform +-sqrt(6 / (fan_in + fan_out)), zero bias."""

    def __init__(self, fan_in: int, fan_out: int):
        super().__init__(fan_in, fan_out)
        uniform_init_(self.weight, fan_in, fan_out)
        nn.init.zeros_(self.bias)


class ExpertLinear(nn.Module):
    """K linear layers blended per sample by the gating weights.

    The weight is kept as (in, K, out) so that x @ weight.view(in, K * out) is one dense matrix
    product over all experts (the export writes it as (K, in, out), one matrix per expert).
    """

    def __init__(self, experts: int, fan_in: int, fan_out: int):
        super().__init__()
        self.experts, self.fan_in, self.fan_out = experts, fan_in, fan_out
        self.weight = nn.Parameter(torch.empty(fan_in, experts, fan_out))
        self.bias = nn.Parameter(torch.zeros(experts, fan_out))
        for k in range(experts):
            uniform_init_(self.weight[:, k], fan_in, fan_out)

    def forward(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        every = (x @ self.weight.view(self.fan_in, -1)).view(-1, self.experts, self.fan_out)  # (B, K, out)
        return torch.bmm(w.unsqueeze(1), every).squeeze(1) + w @ self.bias

    def expert_weights(self) -> torch.Tensor:
        """(K, in, out)."""
        return self.weight.permute(1, 0, 2)


class GatingNetwork(nn.Module):
    """Phases -> 128 -> 128 -> K: ELU, ELU, softmax; dropout on the input and after each hidden layer."""

    def __init__(self, gating_size: int, experts: int, hidden=(128, 128), dropout: float = 0.3):
        super().__init__()
        sizes = [gating_size, *hidden, experts]
        self.layers = nn.ModuleList(Dense(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.dropout = nn.Dropout(dropout)

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        h = g
        for i, layer in enumerate(self.layers):
            h = layer(self.dropout(h))
            if i < len(self.layers) - 1:
                h = F.elu(h)
        return torch.softmax(h, dim=-1)


class MotionNetwork(nn.Module):
    """Input -> 512 -> 512 -> output with K blended experts per layer: ELU, ELU, linear."""

    def __init__(self, input_size: int, output_size: int, experts: int, hidden=(512, 512), dropout: float = 0.3):
        super().__init__()
        sizes = [input_size, *hidden, output_size]
        self.layers = nn.ModuleList(ExpertLinear(experts, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(self.dropout(h), w)
            if i < len(self.layers) - 1:
                h = F.elu(h)
        return h


class MixtureOfExperts(nn.Module):
    """The motion model: y = motion(x, gating(g)), on normalised inputs and outputs."""

    def __init__(self, input_size: int, gating_size: int, output_size: int, experts: int = 8,
                 hidden=(512, 512), gating_hidden=(128, 128), dropout: float = 0.3):
        super().__init__()
        self.gating = GatingNetwork(gating_size, experts, gating_hidden, dropout)
        self.motion = MotionNetwork(input_size, output_size, experts, hidden, dropout)

    @classmethod
    def from_config(cls, config, layout: FeatureLayout) -> "MixtureOfExperts":
        return cls(layout.input_size, layout.gating_size, layout.output_size, config.experts, config.hidden,
                   config.gating_hidden, config.dropout)

    def forward(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.motion(x, self.gating(g))


# -- the baselines (addon/core/runtime/gating.py defines them; docs/evaluation.md compares them) ---------

class InputGating(GatingNetwork):
    """MANN: the gating network on columns of the normalised motion input (foot contacts, trajectory
    velocity: `gating.mann_columns`), no phases."""

    def __init__(self, columns, experts: int, hidden=(128, 128), dropout: float = 0.3):
        super().__init__(len(columns), experts, hidden, dropout)
        self.register_buffer("columns", torch.as_tensor(columns, dtype=torch.int64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102 - x is the motion input here
        return super().forward(x[:, self.columns])


def catmull_rom_weights(phase: torch.Tensor, points: int = arch.PFNN_CONTROL_POINTS) -> torch.Tensor:
    """Torch twin of `gating.catmull_rom_weights`: (B,) phases -> (B, points) cyclic spline weights."""
    p = torch.remainder(phase, 1.0) * points
    k = torch.floor(p).clamp(max=points - 1)
    t = p - k
    t2, t3 = t * t, t * t * t
    basis = torch.stack([-0.5 * t + t2 - 0.5 * t3, 1.0 - 2.5 * t2 + 1.5 * t3,
                         0.5 * t + 2.0 * t2 - 1.5 * t3, -0.5 * t2 + 0.5 * t3], dim=-1)
    index = torch.remainder(k.long()[:, None] + torch.arange(-1, 3, device=phase.device), points)
    return torch.zeros(len(phase), points, dtype=phase.dtype, device=phase.device).scatter_add_(1, index, basis)


class PhaseFunction(nn.Module):
    """PFNN: the expert weights are the Catmull-Rom weights of one global phase, read from the
    (normalised) gating input: the angle of left foot's phase vector - right foot's, current key."""

    def __init__(self, layout: FeatureLayout, g_mean, g_std):
        super().__init__()
        cols = arch.pfnn_phase_columns(layout)
        self.register_buffer("columns", torch.as_tensor(cols, dtype=torch.int64))
        self.register_buffer("mean", torch.as_tensor(g_mean, dtype=torch.float32)[cols])
        self.register_buffer("std", torch.as_tensor(g_std, dtype=torch.float32)[cols])

    def phase(self, g: torch.Tensor) -> torch.Tensor:
        raw = g[:, self.columns] * self.std + self.mean  # (B, 2 feet, 2)
        v = raw[:, 0] - raw[:, 1]
        return torch.remainder(torch.atan2(v[:, 0], v[:, 1]) / (2 * math.pi), 1.0)

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        return catmull_rom_weights(self.phase(g))


class BaselineNetwork(nn.Module):
    """The motion network of `MixtureOfExperts` with the expert weights of another architecture:
    `mann` (gating network on motion-input columns), `pfnn` (phase function), `mlp` (one expert)."""

    def __init__(self, architecture: str, layout: FeatureLayout, g_mean, g_std, experts: int = 8,
                 hidden=(512, 512), gating_hidden=(128, 128), dropout: float = 0.3):
        super().__init__()
        if architecture not in ("mann", "pfnn", "mlp"):
            raise ValueError(f"unknown baseline architecture {architecture!r}")
        self.architecture = architecture
        experts = arch.experts_of(architecture, experts)
        if architecture == "mann":
            self.gating = InputGating(arch.mann_columns(layout), experts, gating_hidden, dropout)
        elif architecture == "pfnn":
            self.gating = PhaseFunction(layout, g_mean, g_std)
        else:
            self.gating = None
        self.motion = MotionNetwork(layout.input_size, layout.output_size, experts, hidden, dropout)

    def expert_weights(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        if self.architecture == "mann":
            return self.gating(x)
        if self.architecture == "pfnn":
            return self.gating(g)
        return torch.ones(len(x), 1, dtype=x.dtype, device=x.device)

    def forward(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.motion(x, self.expert_weights(x, g))


def build_motion_model(config, layout: FeatureLayout, g_mean, g_std) -> nn.Module:
    """The motion model of `config.architecture` (lmp: `MixtureOfExperts`, built exactly as before)."""
    architecture = getattr(config, "architecture", arch.DEFAULT_ARCHITECTURE)
    if architecture == "lmp":
        return MixtureOfExperts.from_config(config, layout)
    return BaselineNetwork(architecture, layout, g_mean, g_std, config.experts, config.hidden, config.gating_hidden,
                           config.dropout)


# -- the generative control model ------------------------------------------------------------------

def _mlp(sizes, dropout: float) -> nn.Sequential:
    """Dense layers with ReLU (and dropout) between them, linear at the end."""
    layers = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(Dense(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class ControlAutoencoder(nn.Module):
    """221 -> 256 -> 110 (latent) -> 256 -> 221, ReLU, dropout 0.3 in training; linear latent and output."""

    def __init__(self, size: int = 221, hidden: int = 256, latent: int = 110, dropout: float = 0.3):
        super().__init__()
        self.encoder = _mlp([size, hidden, latent], dropout)
        self.decoder = _mlp([latent, hidden, size], dropout)

    @classmethod
    def from_config(cls, config, layout: FeatureLayout) -> "ControlAutoencoder":
        block = layout.input("control")
        return cls(block.stop - block.start, config.control_hidden, config.control_latent, config.control_dropout)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(c))


class ControlDiscriminator(nn.Module):
    """221 -> 128 -> 64 -> 32 -> 1, ReLU; gives the logit (sigmoid(logit) = probability of 'real')."""

    def __init__(self, size: int = 221, hidden=(128, 64, 32)):
        super().__init__()
        self.net = _mlp([size, *hidden, 1], 0.0)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        return self.net(c).squeeze(-1)


def generator_loss(autoencoder, discriminator, real: torch.Tensor, adversarial: float = 1.0):
    """MSE reconstruction + adversarial BCE (the discriminator should call the reconstruction real)."""
    fake = autoencoder(real)
    reconstruction = F.mse_loss(fake, real)
    logit = discriminator(fake)
    fool = F.binary_cross_entropy_with_logits(logit, torch.ones_like(logit))
    return reconstruction + adversarial * fool, reconstruction, fake


def discriminator_loss(discriminator, real: torch.Tensor, fake: torch.Tensor):
    """BCE real -> 1, reconstruction -> 0 (one forward over both halves)."""
    logit = discriminator(torch.cat([real, fake.detach()]))
    target = torch.cat([torch.ones(len(real)), torch.zeros(len(fake))]).to(logit)
    return F.binary_cross_entropy_with_logits(logit, target)


# -- phase feedback (teacher forcing) --------------------------------------------------------------

def _angle(vec: torch.Tensor) -> torch.Tensor:
    return torch.atan2(vec[..., 0], vec[..., 1]) / (2 * math.pi)


def advance_phases(current: torch.Tensor, update: torch.Tensor, state: torch.Tensor,
                   blend: float = PHASE_BLEND) -> torch.Tensor:
    """Torch twin of addon.core.features.advance_phases: next phase vectors (..., 2)."""
    phi = _angle(current)
    a = phi + _angle(update)
    diff = torch.remainder(_angle(state) - phi + 0.5, 1.0) - 0.5
    b = phi + diff
    va = torch.stack([torch.sin(2 * math.pi * a), torch.cos(2 * math.pi * a)], dim=-1)
    vb = torch.stack([torch.sin(2 * math.pi * b), torch.cos(2 * math.pi * b)], dim=-1)
    mixed = va + (vb - va) * blend
    direction = mixed / torch.linalg.vector_norm(mixed, dim=-1, keepdim=True).clamp_min(1e-9)
    return direction * torch.linalg.vector_norm(update, dim=-1, keepdim=True)


class PhaseFeedback:
    """Next frame's gating input from this frame's gating input and prediction, all normalised.

    Keys now..+1 s (6..12) of the gating block are replaced by advance_phases(those keys, update,
    state) with the predicted update and state vectors (de-normalised, then normalised again);
    the past keys (0..5) keep the recorded ones.
    """

    def __init__(self, layout: FeatureLayout, g_mean, g_std, y_mean, y_std):
        contacts = len(layout.contact_bones)
        self.gate, self.updates, self.contacts = layout.gate("phases"), layout.output("phase_updates"), contacts
        as_tensor = lambda a, s: torch.as_tensor(a, dtype=torch.float32)[s]
        self.g_mean = as_tensor(g_mean, self.gate).view(KEYS, contacts, 2)[PAST_KEYS:]
        self.g_std = as_tensor(g_std, self.gate).view(KEYS, contacts, 2)[PAST_KEYS:]
        self.u_mean = as_tensor(y_mean, self.updates).view(PHASE_KEYS, contacts, 4)
        self.u_std = as_tensor(y_std, self.updates).view(PHASE_KEYS, contacts, 4)

    def to(self, device) -> "PhaseFeedback":
        for name in ("g_mean", "g_std", "u_mean", "u_std"):
            setattr(self, name, getattr(self, name).to(device))
        return self

    def __call__(self, g_prev: torch.Tensor, y_prev: torch.Tensor, g_next: torch.Tensor) -> torch.Tensor:
        n = len(g_prev)
        now = g_prev[:, self.gate].reshape(n, KEYS, self.contacts, 2)[:, PAST_KEYS:]
        current = now * self.g_std + self.g_mean
        out = y_prev[:, self.updates].reshape(n, PHASE_KEYS, self.contacts, 4) * self.u_std + self.u_mean
        advanced = (advance_phases(current, out[..., :2], out[..., 2:]) - self.g_mean) / self.g_std
        result = g_next.clone()
        view = result[:, self.gate].reshape(n, KEYS, self.contacts, 2)
        view[:, PAST_KEYS:] = advanced
        result[:, self.gate] = view.reshape(n, -1)
        return result


class SequenceUnroll(nn.Module):
    """Runs the motion model over (B, L) frame sequences with phase feedback; one forward per step.

    For frames 1..L-1, where `feedback[:, t - 1]` is set, the gating input's keys now..+1 s come
    from advancing the previous frame's gating input with the previous frame's predicted phase
    updates (no gradient through that path), else from the data.
    """

    def __init__(self, model: MixtureOfExperts, feedback: PhaseFeedback):
        super().__init__()
        self.model, self.feedback = model, feedback

    def forward(self, x: torch.Tensor, g: torch.Tensor, feedback: torch.Tensor) -> torch.Tensor:
        outputs, g_prev = [], None
        for t in range(x.shape[1]):
            g_t = g[:, t]
            if t > 0:
                with torch.no_grad():
                    fed = self.feedback(g_prev, outputs[-1].detach(), g_t)
                g_t = torch.where(feedback[:, t - 1, None], fed, g_t)
            outputs.append(self.model(x[:, t], g_t))
            g_prev = g_t
        return torch.stack(outputs, dim=1)
