"""A training run in a subprocess: start it, read its progress, cancel it, get its bundle.

No bpy here: the modal operator (`ops.train_ops`) calls `poll()` from its timer and copies the
progress into properties; scripts, background Blender and the tests call `wait()`. The trainer is
`python -m training --library CLIPS --out RUN --progress-json ...` run through `launcher.py` with
the "Trainer Python" (a Python that has PyTorch). Two reader threads only move the subprocess's
stdout and stderr lines into a queue; everything else happens on the caller's thread.

stdout carries the trainer's JSON progress lines (`{"event": "start" | "step" | "epoch" | "done" |
"error", ...}`, training/train.py) between its plain lines (dataset building, the configuration);
stderr carries its messages, the last `error: ...` line of which is what a failure reports.

Cancel sends SIGINT (Windows: terminate), so the trainer stops like Ctrl+C: its checkpoints are
written atomically, a kill at any moment leaves the last finished epoch's checkpoint and no
half-written file, and `resume=True` continues from it. A trainer that does not stop within
`grace_s` is terminated, then killed.
"""
from __future__ import annotations

import collections
import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ...core.errors import CourtsideError
from . import launcher

ADDON_DIR = Path(__file__).resolve().parents[2]  # the add-on package: addon/ or the extension folder
CHECKPOINT = "checkpoint.pt"
BUNDLE = "model.npz"
PYTHON_HINT = "set the Courtside add-on preference 'Trainer Python' to a Python that has PyTorch"

# Session states (also the progress properties' values).
IDLE, RUNNING, FINISHED, FAILED, CANCELLED = "IDLE", "RUNNING", "FINISHED", "FAILED", "CANCELLED"


@dataclass
class TrainingProgress:
    """What the trainer said last. Numbers are None until the trainer has reported them."""

    state: str = IDLE
    phase: str = ""  # "starting", "dataset", "motion", "control", "done"
    status: str = ""  # the trainer's last plain line (dataset building, notes)
    step: int = 0  # motion and control steps together
    total_steps: int = 0
    epoch: int = 0  # 1-based: the epoch running, or the one just finished
    epochs: int = 0  # motion + control epochs
    epochs_done: int = 0  # finished (checkpointed) epochs
    loss: float | None = None
    val_loss: float | None = None
    eta_s: float | None = None
    resumed: bool = False
    bundle: str | None = None
    error: str | None = None
    seconds: float = 0.0

    @property
    def fraction(self) -> float:
        if self.state == FINISHED:
            return 1.0
        return min(1.0, self.step / self.total_steps) if self.total_steps else 0.0


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _pump(stream, tag: str, lines: queue.Queue) -> None:
    """Reader thread: the subprocess's lines into the queue, then (tag, None) at the end. No bpy."""
    try:
        for line in stream:
            lines.put((tag, line.rstrip("\r\n")))
    except (OSError, ValueError):
        pass
    finally:
        lines.put((tag, None))


def error_line(lines) -> str | None:
    """The message of the last `error: ...` line (also argparse's `prog: error: ...`)."""
    for line in reversed(list(lines)):
        text = line.strip()
        if text.startswith("error: "):
            return text[len("error: "):]
        head, sep, tail = text.partition(": error: ")
        if sep and head in ("python -m training", "launcher.py", "courtside train"):  # argparse
            return tail
    return None


class TrainingSession:
    """One run of the trainer on `clips` (mocap files) into the run folder `run_dir`."""

    def __init__(self, clips, run_dir, *, python: str | None = None, addon_dir=ADDON_DIR,
                 sidecar_folder: str | None = None, epochs: int | None = None, control_epochs: int | None = None,
                 experts: int | None = None, hidden=None, seed: int | None = None, device: str | None = None,
                 threads: int | None = None, balance_share: float | None = None, float16: bool = False,
                 resume: bool = False, start_over: bool = False,
                 extra_args=(), grace_s: float = 3.0):
        self.clips = [str(c) for c in clips]
        self.run_dir = Path(run_dir)
        self.python = str(python) if python else sys.executable
        self.addon_dir = Path(addon_dir)
        self.sidecar_folder = sidecar_folder
        self.options = {"epochs": epochs, "control-epochs": control_epochs, "experts": experts, "seed": seed,
                        "device": device, "threads": threads, "balance-share": balance_share}
        if isinstance(hidden, int):
            hidden = (hidden, hidden)
        self.hidden = tuple(hidden) if hidden else None
        self.float16 = float16
        self.resume = resume
        self.start_over = start_over
        self.extra_args = [str(a) for a in extra_args]
        self.skipped: list[str] = []  # library clips left out (set by the caller, for its report)
        self.grace_s = grace_s
        self.progress = TrainingProgress()
        self.events: collections.deque = collections.deque(maxlen=5000)  # parsed JSON events, newest last
        self.stdout_tail: collections.deque = collections.deque(maxlen=200)
        self.stderr_tail: collections.deque = collections.deque(maxlen=200)
        self.process: subprocess.Popen | None = None
        self._lines: queue.Queue = queue.Queue()
        self._open_streams = 0
        self._error_event: str | None = None
        self._cancel_at: float | None = None
        self._exit_seen_at: float | None = None
        self._started = 0.0

    # -- the command ---------------------------------------------------------------------------

    def arguments(self) -> list[str]:
        """The trainer's arguments (`python -m training ...`)."""
        args = ["--library", *self.clips]
        if self.sidecar_folder:
            args += ["--sidecar-dir", str(self.sidecar_folder)]
        args += ["--out", str(self.run_dir), "--progress-json"]
        for flag, value in self.options.items():
            if value is not None:
                args += [f"--{flag}", str(value)]
        if self.hidden:
            args += ["--hidden", ",".join(str(int(h)) for h in self.hidden)]
        if self.float16:
            args.append("--float16")
        if self.resume:
            args.append("--resume")
        return args + self.extra_args

    def command(self) -> list[str]:
        return launcher.command(self.python, self.addon_dir, self.arguments())

    @property
    def checkpoint(self) -> Path:
        return self.run_dir / CHECKPOINT

    # -- start / poll / cancel -----------------------------------------------------------------

    def start(self) -> "TrainingSession":
        """Start the trainer; a CourtsideError when it cannot start (no Python there, a run folder that
        cannot be made, a checkpoint that would be overwritten)."""
        if self.process is not None:
            raise CourtsideError("this training session was already started")
        if not self.clips:
            raise CourtsideError("no clips to train on: import clips into the clip library first")
        python = Path(self.python)
        if not python.is_file():
            raise CourtsideError(f"the Trainer Python '{self.python}' does not exist; {PYTHON_HINT}")
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CourtsideError(f"cannot make the run folder ({exc.strerror or exc})", self.run_dir) from None
        if self.checkpoint.is_file() and not self.resume:
            if not self.start_over:
                raise CourtsideError("the run folder already holds a checkpoint: resume it or start over",
                                     self.run_dir)
            self.discard_checkpoint()
        env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONIOENCODING="utf-8")
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0) if sys.platform == "win32" else 0
        try:
            self.process = subprocess.Popen(
                self.command(), cwd=self.run_dir, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True, encoding="utf-8", errors="replace", bufsize=1,
                creationflags=flags)
        except OSError as exc:
            raise CourtsideError(f"cannot run the Trainer Python '{self.python}' ({exc.strerror or exc}); "
                                 f"{PYTHON_HINT}") from None
        self._started = time.perf_counter()
        self.progress = TrainingProgress(state=RUNNING, phase="starting", status="starting the trainer",
                                         resumed=self.resume)
        for stream, tag in ((self.process.stdout, "out"), (self.process.stderr, "err")):
            threading.Thread(target=_pump, args=(stream, tag, self._lines), daemon=True,
                             name=f"courtside-trainer-{tag}").start()
            self._open_streams += 1
        return self

    @property
    def running(self) -> bool:
        return self.progress.state == RUNNING

    def poll(self, max_lines: int = 5000) -> TrainingProgress:
        """Take the lines the trainer wrote since the last call; notice its end. Never blocks."""
        if self.process is None or not self.running:
            return self.progress
        for _ in range(max_lines):
            try:
                tag, line = self._lines.get_nowait()
            except queue.Empty:
                break
            if line is None:
                self._open_streams -= 1
            elif tag == "out":
                self._stdout_line(line)
            else:
                self.stderr_tail.append(line)
        self.progress.seconds = time.perf_counter() - self._started
        code = self.process.poll()
        if code is None:
            self._escalate_cancel()
            return self.progress
        now = time.perf_counter()
        self._exit_seen_at = self._exit_seen_at or now
        # The readers deliver the last lines after the exit; wait for both ends (or give up after 2 s).
        if self._open_streams > 0 and self._lines.empty() and now - self._exit_seen_at < 2.0:
            return self.progress
        if self._open_streams > 0 and not self._lines.empty():
            return self.poll(max_lines)
        self._finish(code)
        return self.progress

    def wait(self, timeout: float | None = None, interval: float = 0.05, on_progress=None) -> TrainingProgress:
        """Poll until the run ends (for scripts and background Blender); `timeout` then cancels it."""
        deadline = None if timeout is None else time.perf_counter() + timeout
        while self.running:
            progress = self.poll()
            if on_progress is not None:
                on_progress(progress)
            if not self.running:
                break
            if deadline is not None and time.perf_counter() > deadline and self._cancel_at is None:
                self.cancel()
            time.sleep(interval)
        return self.progress

    def cancel(self) -> None:
        """Ask the trainer to stop (returns at once; `poll()` sees it end)."""
        if self.process is None or not self.running or self._cancel_at is not None:
            return
        self._cancel_at = time.perf_counter()
        self.progress.status = "cancelling"
        try:
            if sys.platform == "win32":
                self.process.terminate()
            else:
                self.process.send_signal(signal.SIGINT)
        except OSError:
            pass

    @property
    def cancelled(self) -> bool:
        return self._cancel_at is not None

    def result(self) -> Path | None:
        """The bundle of a finished run; None while running or when cancelled; a failure raises its error."""
        if self.progress.state == FAILED:
            raise CourtsideError(self.progress.error or "training failed")
        if self.progress.state == FINISHED and self.progress.bundle:
            return Path(self.progress.bundle)
        return None

    def discard_checkpoint(self) -> None:
        """Start over: remove the checkpoint and what belongs to it (the dataset is kept for reuse)."""
        for name in (CHECKPOINT, "checkpoint.previous.pt", "checkpoint.corrupt.pt", "history.json", "config.json"):
            try:
                (self.run_dir / name).unlink(missing_ok=True)
            except OSError as exc:
                raise CourtsideError(f"cannot remove the old checkpoint ({exc.strerror or exc})",
                                     self.run_dir / name) from None

    # -- inside ----------------------------------------------------------------------------------

    def _stdout_line(self, line: str) -> None:
        event = None
        if line.startswith("{"):
            try:
                event = json.loads(line)
            except ValueError:
                event = None
        if not isinstance(event, dict) or "event" not in event:
            self.stdout_tail.append(line)
            if line.strip():
                self.progress.status = line.strip()
                if line.startswith("dataset:"):
                    self.progress.phase = "dataset"
            return
        self.events.append(event)
        self._apply(event)

    def _apply(self, event: dict) -> None:
        p = self.progress
        kind = event.get("event")
        if kind == "error":
            self._error_event = str(event.get("message") or "training failed")
            return
        for key in ("step", "total_steps", "epoch", "epochs"):
            if isinstance(event.get(key), int):
                setattr(p, key, event[key])
        if "eta_s" in event:
            p.eta_s = _number(event["eta_s"])
        if kind == "start":
            p.resumed = bool(event.get("resumed"))
            p.epochs_done = p.epoch
            p.phase = "motion"
            p.status = "resuming" if p.resumed else "training"
        elif kind == "step":
            p.phase = str(event.get("model") or p.phase)
            p.loss = _number(event.get("loss"))
            p.status = f"epoch {p.epoch}/{p.epochs} {p.phase}"
        elif kind == "epoch":
            p.phase = str(event.get("model") or p.phase)
            p.epochs_done = p.epoch
            p.loss = _number(event.get("loss"))
            if _number(event.get("val_loss")) is not None:
                p.val_loss = _number(event.get("val_loss"))
            p.status = f"epoch {p.epoch}/{p.epochs} done, checkpoint saved"
        elif kind == "done":
            p.phase = "done"
            p.bundle = event.get("bundle")
            p.status = "bundle written"

    def _escalate_cancel(self) -> None:
        if self._cancel_at is None:
            return
        waited = time.perf_counter() - self._cancel_at
        try:
            if waited > 2 * self.grace_s:
                self.process.kill()
            elif waited > self.grace_s:
                self.process.terminate()
        except OSError:
            pass

    def _finish(self, code: int) -> None:
        p = self.progress
        p.seconds = time.perf_counter() - self._started
        p.eta_s = None
        self._remove_temporary_files()
        if self._cancel_at is not None and not (code == 0 and p.bundle):
            p.state = CANCELLED
            p.status = "cancelled" + (f" after epoch {p.epochs_done}" if p.epochs_done else "")
            return
        bundle = Path(p.bundle) if p.bundle else self.run_dir / BUNDLE
        if code == 0 and bundle.is_file():
            p.state, p.bundle, p.phase, p.status = FINISHED, str(bundle), "done", "finished"
            p.step = max(p.step, p.total_steps)
            return
        p.state = FAILED
        p.error = self._error_event or error_line(self.stderr_tail) or self._exit_message(code)
        if code == launcher.EXIT_NO_TORCH and PYTHON_HINT not in p.error:
            p.error += f"; {PYTHON_HINT}"
        p.status = "failed"

    def _exit_message(self, code: int) -> str:
        if code == 0:
            return "the trainer ended without writing a bundle"
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = str(-code)
            return f"the trainer was stopped by signal {name} (out of memory?)"
        last = next((line.strip() for line in reversed(self.stderr_tail) if line.strip()), "")
        return f"the trainer exited with code {code}" + (f": {last}" if last else "")

    def _remove_temporary_files(self) -> None:
        """Partial writes of a process killed while writing (`write_atomic` names them `.NAME.*.tmp`)."""
        try:
            for stale in self.run_dir.glob(".*.tmp"):
                stale.unlink(missing_ok=True)
        except OSError:
            pass


def checkpoint_info(run_dir) -> dict | None:
    """{"epochs_done", "epochs"} of the run folder's checkpoint (from history.json / config.json, so no
    torch is needed), or None when there is no checkpoint."""
    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).is_file():
        return None
    info = {"epochs_done": None, "epochs": None}
    try:
        history = json.loads((run_dir / "history.json").read_text(encoding="utf-8"))
        info["epochs_done"] = len(history) if isinstance(history, list) else None
    except (OSError, ValueError):
        pass
    try:
        config = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
        info["epochs"] = int(config.get("epochs", 0)) + int(config.get("control_epochs", 0))
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    return info
