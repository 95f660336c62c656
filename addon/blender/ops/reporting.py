"""The one way an operator reports a failure: `@reports_errors` on its execute / invoke / modal.

A CourtsideError (bad input, a file problem: the user can act on it) is reported as an ERROR with
its message; any other exception is a bug or a Blender failure: its traceback goes to the console
and the report says "unexpected error (Type: message)". Either way the operator returns
{'CANCELLED'}, so the UI shows a report, never a traceback. Clean-up that must run first (a timer,
a progress bar) is the method's own `try / finally`.
"""
from __future__ import annotations

import functools
import traceback

from ...core.errors import CourtsideError
from ..jobs.errors import unexpected_text


def _reported(operator, method, *args):
    try:
        return method(operator, *args)
    except CourtsideError as error:
        operator.report({'ERROR'}, operator.error_wording(error) if hasattr(operator, "error_wording") else str(error))
    except Exception as error:  # noqa: BLE001 - a report, never a traceback in the UI
        traceback.print_exc()
        operator.report({'ERROR'}, unexpected_text(error))
    return {'CANCELLED'}


def reports_errors(method):
    """Decorate an operator method: execute(self, context), invoke / modal(self, context, event) or a
    helper (self, context, argument). Blender checks the argument count of execute, invoke and modal,
    so the wrapper has the method's own. An operator with an `error_wording(error)` method words its
    CourtsideError reports itself (default: the error's message)."""
    if method.__code__.co_argcount == 2:
        @functools.wraps(method)
        def reporting(self, context):
            return _reported(self, method, context)
    else:
        @functools.wraps(method)
        def reporting(self, context, argument):
            return _reported(self, method, context, argument)
    return reporting
