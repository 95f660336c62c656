"""Running Blender (the bpy module) inside a `courtside` command: registering the add-on from the
source tree, silencing Blender's console output, saving a .blend without ever leaving half a file."""
from __future__ import annotations

import contextlib
import io
import os
import sys
from pathlib import Path


def report_text(error: Exception) -> str:
    """The report of a bpy.ops RuntimeError, without Blender's "Error: " prefix."""
    text = str(error).strip()
    return text.removeprefix("Error: ").strip()


def ensure_registered() -> None:
    import bpy

    if not hasattr(bpy.types.Scene, "courtside"):
        import addon

        addon.register()


def save_blend(target: Path) -> None:
    """Save to a temporary name in the target folder, then rename: never a half-written .blend."""
    import bpy

    from addon.core.atomic import write_atomic_path

    def save(tmp: Path) -> None:
        with quiet():
            bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False, copy=True)

    write_atomic_path(Path(target).resolve(), save)


@contextlib.contextmanager
def quiet():
    """Silence Blender's console output (C and Python) around a call; ours is printed afterwards."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def leave(code: int) -> int:
    """Exit code `code` now where the bpy module cannot exit by itself, else return it.

    bpy 4.2 crashes (SIGSEGV) and bpy 4.5 hangs in its own exit handler once a property with a Python
    callback (get/set/update) was registered, even after unregistering; bpy 5.0 exits cleanly. The
    work is done by then, so flush and leave without running that handler.
    """
    bpy = sys.modules.get("bpy")
    if bpy is not None and tuple(bpy.app.version) < (5, 0, 0):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
