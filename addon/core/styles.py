"""Noise-seed styles for the generative control model (lmp.md section 8), numpy only.

A style is a seed and an amplitude: at run time the control block of the motion network's input
goes through the control autoencoder, and `amplitude * eps` is added to its latent code, where eps
is drawn once per character from N(0, latent_std) with that seed. The same seed gives the same
motion, another seed another "personality"; amplitude 0 leaves the control block untouched
(deterministic, no autoencoder pass at all). What the controller applies is bounded: the latent offset to
the paper's usable band (`bound_noise`, at most 0.75 of the latent std), and only the change the
offset makes to the decoded block (decode(z + offset) - decode(z), so the autoencoder's own
reconstruction error never reaches the network), with the commanded trajectory changed by at most
`CONTROL_BAND` (`bound_control`). With `blending` the character keeps drawing new seeds
from its own generator and blends from one noise vector to the next over `blend_s` seconds every
`period_s` seconds (paper: "blending in and out the noise of randomly chosen seeds").

Presets are JSON files, `presets/styles/<name>.json` shipped with Courtside and the same in a user
folder (the Blender side passes `bpy.utils.extension_path_user(...)/styles`); a user preset with
the name of a shipped one wins:

    {"name": "loose", "seed": 7, "amplitude": 0.75, "blending": {"period_s": 3.0, "blend_s": 1.0},
     "description": "..."}
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import write_text_atomic
from .errors import CourtsideError
from .jsonfile import json_files, read_json
from .names import file_in
from .presets import shipped_folder

PRESETS = shipped_folder("styles")
MAX_AMPLITUDE = 3.0  # the paper: above 1 latent std the motion deviates; 3 is already corrupt
# The paper's usable noise band (lmp.md section 8): 0.25 to 0.75 of the latent std keeps the variation
# under control, above 1 the motion deviates. Whatever a preset's amplitude, the latent offset run time
# applies is bounded by the band's top (`bound_noise`).
NOISE_BAND = (0.25, 0.75)
NOISE_TAIL = 2.0  # no latent dimension is moved by more than this many times the band's top (x its std)
# How much a style may change the commanded part of the control block (the current and future keys'
# position, direction, velocity and actions, normalised), in units of each column's std (`bound_control`).
CONTROL_BAND = 0.1


@dataclass(frozen=True)
class Blending:
    period_s: float = 3.0  # a new random seed every period
    blend_s: float = 1.0  # ... blended in over this long

    def to_json(self) -> dict:
        return {"period_s": self.period_s, "blend_s": self.blend_s}


@dataclass(frozen=True)
class Style:
    name: str = "steady"
    seed: int = 0
    amplitude: float = 0.0
    blending: Blending | None = None
    description: str = ""

    @property
    def deterministic(self) -> bool:
        return self.amplitude == 0.0

    def to_json(self) -> dict:
        return {"name": self.name, "seed": self.seed, "amplitude": self.amplitude,
                "blending": None if self.blending is None else self.blending.to_json(),
                "description": self.description}

    def with_seed(self, seed: int) -> "Style":
        return Style(self.name, int(seed), self.amplitude, self.blending, self.description)


STEADY = Style()


def style_from_json(data, source="") -> Style:
    """A Style from a preset's JSON object; errors name the file and the key."""
    if not isinstance(data, dict):
        raise CourtsideError("a style preset must be a JSON object", source)
    unknown = set(data) - {"name", "seed", "amplitude", "blending", "description"}
    if unknown:
        raise CourtsideError(f"unknown style key(s): {', '.join(sorted(unknown))}", source)
    name = data.get("name", Path(str(source)).stem if source else "style")
    if not isinstance(name, str) or not name:
        raise CourtsideError("style 'name' must be a non-empty string", source)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CourtsideError(f"style 'seed' must be a whole number >= 0, not {seed!r}", source)
    amplitude = data.get("amplitude", 0.0)
    if isinstance(amplitude, bool) or not isinstance(amplitude, (int, float)) or not 0.0 <= amplitude <= MAX_AMPLITUDE:
        raise CourtsideError(f"style 'amplitude' must be a number in [0, {MAX_AMPLITUDE}], not {amplitude!r}", source)
    blending = data.get("blending")
    if blending is not None:
        if not isinstance(blending, dict) or set(blending) - {"period_s", "blend_s"}:
            raise CourtsideError("style 'blending' must be null or {\"period_s\": s, \"blend_s\": s}", source)
        period, blend = blending.get("period_s", 3.0), blending.get("blend_s", 1.0)
        for key, value in (("period_s", period), ("blend_s", blend)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise CourtsideError(f"style 'blending.{key}' must be a positive number of seconds", source)
        if blend > period:
            raise CourtsideError("style 'blending.blend_s' must not be longer than 'period_s'", source)
        blending = Blending(float(period), float(blend))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise CourtsideError("style 'description' must be a string", source)
    return Style(name, int(seed), float(amplitude), blending, description)


def read_style(path) -> Style:
    return style_from_json(read_json(path, "style preset"), Path(path))


def save_style(style: Style, folder) -> Path:
    """Write `style` as a preset `<folder>/<its name>.json`, atomically; returns the file.

    The name is the user's (or a file's) text, so the file name is `names.safe_component` of it and
    is checked to stay inside `folder`; the preset keeps its name as written inside the JSON."""
    folder = Path(folder)
    path = file_in(folder, style.name, ".json", fallback="style")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CourtsideError(f"cannot make the style folder ({exc.strerror or exc})", folder) from None
    write_text_atomic(path, json.dumps(style.to_json(), indent=1) + "\n")
    return path


def load_styles(user_folder=None) -> dict[str, Style]:
    """Every style preset by name: the shipped ones, then the user's (which win on a name clash)."""
    styles = {}
    for path in json_files(PRESETS, user_folder):
        style = read_style(path)
        styles[style.name] = style
    return styles


def get_style(style=None, user_folder=None) -> Style:
    """A Style from a Style, a preset name, a JSON object or None (steady)."""
    if style is None:
        return STEADY
    if isinstance(style, Style):
        return style
    if isinstance(style, dict):
        return style_from_json(style)
    if isinstance(style, (str, Path)) and str(style).endswith(".json") and Path(style).is_file():
        return read_style(style)
    styles = load_styles(user_folder)
    if style not in styles:
        raise CourtsideError(f"no style preset named '{style}' (have: {', '.join(sorted(styles)) or 'none'})")
    return styles[style]


@dataclass
class StyleNoise:
    """Per-character noise in the control model's latent space: eps ~ N(0, latent_std), seeded.

    `sample(dt)` returns the character's current eps (latent,) for this frame; with blending it
    moves from the current seed's vector to a fresh one along a great circle
    (cos a * e0 + sin a * e1 keeps the distribution N(0, latent_std)).
    """

    style: Style
    latent_std: np.ndarray
    rng: np.random.Generator = field(init=False)
    current: np.ndarray = field(init=False)
    target: np.ndarray | None = field(init=False, default=None)
    clock: float = field(init=False, default=0.0)

    def __post_init__(self):
        self.latent_std = np.asarray(self.latent_std, dtype=np.float64)
        self.rng = np.random.default_rng(self.style.seed)
        self.current = self._draw()

    def _draw(self) -> np.ndarray:
        return self.rng.standard_normal(len(self.latent_std)) * self.latent_std

    def sample(self, dt: float) -> np.ndarray:
        blending = self.style.blending
        if blending is None:
            return self.current
        self.clock += dt
        hold = blending.period_s - blending.blend_s
        if self.target is None and self.clock >= hold:
            self.target = self._draw()
        if self.target is None:
            return self.current
        a = min((self.clock - hold) / blending.blend_s, 1.0) * (math.pi / 2)
        mixed = math.cos(a) * self.current + math.sin(a) * self.target
        if self.clock >= blending.period_s:
            self.current, self.target, self.clock = self.target, None, self.clock - blending.period_s
            return self.current
        return mixed


def bound_noise(offset: np.ndarray, latent_std: np.ndarray, band: float = NOISE_BAND[1],
                tail: float = NOISE_TAIL) -> np.ndarray:
    """A style's latent offsets (..., latent) (amplitude * eps) bounded to the usable noise band: their
    RMS in units of the latent std at most `band` (scaled down as a whole, keeping the direction),
    and no dimension beyond `tail * band` of its std."""
    std = np.maximum(np.asarray(latent_std, dtype=np.float64), 1e-12)
    scaled = np.asarray(offset, dtype=np.float64) / std
    rms = np.sqrt(np.mean(scaled * scaled, axis=-1, keepdims=True))
    scaled = scaled * np.minimum(1.0, band / np.maximum(rms, 1e-12))
    return np.clip(scaled, -tail * band, tail * band) * std


def bound_control(change: np.ndarray, commanded: np.ndarray, limit: float = CONTROL_BAND) -> np.ndarray:
    """A style's change (..., columns) of the normalised control block, with the commanded columns
    (bool mask (columns,)) changed by at most `limit` (their std units): the controls stay in charge."""
    out = np.array(change, dtype=np.float64)
    out[..., commanded] = np.clip(out[..., commanded], -limit, limit)
    return out


__all__ = ["Style", "Blending", "STEADY", "StyleNoise", "load_styles", "get_style", "read_style", "save_style",
           "style_from_json", "PRESETS", "NOISE_BAND", "CONTROL_BAND", "bound_noise", "bound_control"]
