"""An unexpected exception inside a job (a bug, a Blender failure) as the one user-facing error type."""
from __future__ import annotations

import traceback

from ...core.errors import CourtsideError


def unexpected_text(error: Exception) -> str:
    return f"unexpected error ({type(error).__name__}: {error})"


def unexpected(error: Exception, path=None) -> CourtsideError:
    """A CourtsideError saying what went wrong; the traceback goes to the console for the bug report."""
    traceback.print_exc()
    return CourtsideError(unexpected_text(error), path)
