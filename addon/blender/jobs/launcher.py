"""Start the trainer in another Python (one with PyTorch), from the source tree or an installed extension.

    python launcher.py ADDON_DIR [trainer arguments ...]     (what `TrainingSession` runs)

The trainer (`training/`) imports the add-on's core as `addon.core...`. Installed, the add-on is
the package `bl_ext.user_default.courtside` and the extension build bundles `training/` (and
`presets/`) inside its folder; from the source tree, `training/` sits next to `addon/`. Either
way this script registers ADDON_DIR under the module name `addon` (without running Blender code:
the package's `__init__` imports `blender` only in `register()`), puts the folder holding
`training/` first on `sys.path`, and calls `training.__main__.main(arguments)`.

No bpy here: this file runs outside Blender. Exit codes: the trainer's, or 3 when this Python
cannot import PyTorch, numpy or tqdm, 2 for a bad ADDON_DIR. Every failure ends with one
`error: ...` line on stderr.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

LAUNCHER = Path(__file__).resolve()
EXIT_USAGE = 2
EXIT_NO_TORCH = 3
REQUIRED = ("numpy", "torch", "tqdm")


def training_root(addon_dir) -> Path | None:
    """The folder that holds `training/`: the extension folder itself, or the repository beside addon/."""
    addon_dir = Path(addon_dir)
    for root in (addon_dir, addon_dir.parent):
        if (root / "training" / "__main__.py").is_file():
            return root
    return None


def command(python, addon_dir, arguments) -> list[str]:
    """The command line that runs the trainer with `arguments` through the launcher of the add-on in
    `addon_dir` (this file when it has none), unbuffered."""
    own = Path(addon_dir) / "blender" / "jobs" / LAUNCHER.name
    return [str(python), "-u", str(own if own.is_file() else LAUNCHER), str(addon_dir), *map(str, arguments)]


def register_addon(addon_dir: Path) -> None:
    """Make `import addon` (and `addon.core...`) load the package in `addon_dir`."""
    spec = importlib.util.spec_from_file_location("addon", addon_dir / "__init__.py",
                                                  submodule_search_locations=[str(addon_dir)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["addon"] = module
    spec.loader.exec_module(module)


def _fail(message: str, code: int) -> int:
    print(f"error: {message}", file=sys.stderr, flush=True)
    return code


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        return _fail("usage: launcher.py ADDON_DIR [trainer arguments ...]", EXIT_USAGE)
    addon_dir = Path(argv.pop(0)).resolve()
    # Run as a script, this folder (addon/blender/jobs) is first on sys.path: its modules must not shadow others.
    sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != LAUNCHER.parent]
    if not (addon_dir / "__init__.py").is_file() or not (addon_dir / "core").is_dir():
        return _fail(f"{addon_dir} is not the Courtside add-on folder", EXIT_USAGE)
    root = training_root(addon_dir)
    if root is None:
        return _fail(f"the trainer (training/) is not in {addon_dir} or beside it; rebuild the extension",
                     EXIT_USAGE)
    for name in REQUIRED:
        try:
            importlib.import_module(name)
        except Exception as exc:  # ImportError, or a broken install (DLL load failures, ...)
            return _fail(f"this Python ({sys.executable}) cannot import {name} ({type(exc).__name__}: {exc}); "
                         "set the Courtside add-on preference 'Trainer Python' to a Python that has PyTorch, "
                         f"numpy and tqdm ({', '.join(REQUIRED)})", EXIT_NO_TORCH)
    sys.path.insert(0, str(root))
    register_addon(addon_dir)
    try:
        from training.__main__ import main as trainer_main
    except Exception as exc:
        return _fail(f"cannot load the trainer from {root} ({type(exc).__name__}: {exc})", 1)
    print(f"courtside launcher: addon {Path(sys.modules['addon'].__file__).parent}, "
          f"training {Path(sys.modules['training'].__file__).parent}, python {sys.executable}",
          file=sys.stderr, flush=True)
    try:
        return trainer_main(argv)
    except SystemExit as exc:  # argparse: --help, bad flags (its message is already printed)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        print("interrupted: `--resume` continues from the last checkpoint", file=sys.stderr, flush=True)
        return 130
    except Exception as exc:  # a bug: the traceback for the log, then one line for the user
        import traceback

        traceback.print_exc()
        return _fail(f"the trainer stopped unexpectedly ({type(exc).__name__}: {exc})", 1)


if __name__ == "__main__":
    sys.exit(main())
