"""Where the shipped presets are: `<extension>/presets/<kind>` when installed (the extension build
copies presets/ into the package), `<repository>/presets/<kind>` from the source tree."""
from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]  # addon/ in the source tree, the extension folder installed


def shipped_folder(kind: str) -> Path:
    """The folder of the shipped presets of `kind` ("styles", "controls", "models")."""
    for root in (_PACKAGE, _PACKAGE.parent):
        if (root / "presets" / kind).is_dir():
            return root / "presets" / kind
    return _PACKAGE.parent / "presets" / kind


__all__ = ["shipped_folder"]
