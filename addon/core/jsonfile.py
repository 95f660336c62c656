"""Reading the project's small JSON files (presets, tracks) with errors that name the file."""
from __future__ import annotations

import json
from pathlib import Path

from .errors import CourtsideError


def read_json(path, what: str):
    """The parsed content of a JSON file; `what` names it in errors ("control preset", ...)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CourtsideError(f"cannot read {what} ({exc.strerror or exc})", path) from None
    except json.JSONDecodeError as exc:
        raise CourtsideError(f"invalid JSON ({exc.msg})", path, exc.lineno) from None
    except RecursionError:
        raise CourtsideError(f"{what} is nested too deeply to be one", path) from None
    except UnicodeDecodeError:
        raise CourtsideError(f"{what} is not a UTF-8 text file", path) from None


def json_files(*folders) -> list[Path]:
    """The *.json files of the folders that exist, folder by folder, sorted by name."""
    return [p for folder in folders if folder is not None and Path(folder).is_dir()
            for p in sorted(Path(folder).glob("*.json"))]
