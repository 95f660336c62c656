"""Run a script that imports `bpy` in a fresh Python process with an isolated Blender user folder.

`bpy` can be imported once per process, and `BLENDER_USER_RESOURCES` is read at import time, so
each scenario runs in its own process. The script gets `step()` and `emit()` from `PREAMBLE`:
every step records its value or its traceback, and `emit()` prints them as one JSON line.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

RESULT_PREFIX = "COURTSIDE_RESULT "

PREAMBLE = textwrap.dedent(f'''
    import json, sys, traceback
    RESULT = {{}}

    def step(name, function):
        try:
            RESULT[name] = {{"ok": True, "value": function()}}
        except BaseException:
            RESULT[name] = {{"ok": False, "error": traceback.format_exc()}}

    def emit():
        print({RESULT_PREFIX!r} + json.dumps(RESULT, default=str), flush=True)
        # bpy 4.2 / 4.5 crash or hang at exit once an add-on was registered (courtside.blender_session.leave).
        import bpy, os
        if tuple(bpy.app.version) < (5, 0, 0):
            sys.stderr.flush()
            os._exit(0)
''')


class BpyRun:
    """The steps one subprocess recorded, plus its stderr for failure messages."""

    def __init__(self, steps: dict, stdout: str, stderr: str):
        self.steps, self.stdout, self.stderr = steps, stdout, stderr

    def value(self, name: str):
        """The value of a step; a failed or missing step fails the test with its traceback."""
        step = self.steps.get(name)
        assert step is not None, f"step {name!r} did not run\n{self.output_tail()}"
        assert step["ok"], f"step {name!r} failed:\n{step['error']}\n{self.output_tail()}"
        return step["value"]

    def output_tail(self, chars: int = 4000) -> str:
        return f"--- subprocess stdout ---\n{self.stdout[-chars:]}\n--- subprocess stderr ---\n{self.stderr[-chars:]}"


def run_bpy_script(script: str, user_dir: Path, *argv: str, timeout: float = 600) -> BpyRun:
    """Run `PREAMBLE + script` with `user_dir` as Blender's user folder; parse its result line."""
    user_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user_dir))
    env.pop("PYTHONPATH", None)  # Only the installed extension may provide Courtside code.
    process = subprocess.run(
        [sys.executable, "-c", PREAMBLE + textwrap.dedent(script), *argv],
        cwd=user_dir, env=env, capture_output=True, text=True, timeout=timeout,
    )
    lines = [line for line in process.stdout.splitlines() if line.startswith(RESULT_PREFIX)]
    run = BpyRun({}, process.stdout, process.stderr)
    assert process.returncode == 0 and lines, (
        f"bpy subprocess exited with {process.returncode} and {len(lines)} result lines\n{run.output_tail()}"
    )
    run.steps = json.loads(lines[-1][len(RESULT_PREFIX):])
    return run
