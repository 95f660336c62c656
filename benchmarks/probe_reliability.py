"""Hostile-input probes through the real product paths; writes the table docs/reliability.md.

    python benchmarks/probe_reliability.py [--quick] [--seed N] [--only NAME ...] [--no-write]

Every input is generated here, from the seed, in a temporary folder (../shared is only read: one
CMU clip is copied). Each input goes through core readers (in a worker process), the `courtside`
command (`python -m courtside ...`, one process per input) and the add-on's operators (the bpy
module, in a worker process). A worker that dies, hangs past its bound or passes its memory bound
is restarted after the input that did it, which is counted as a crash.

Outcomes per input: clean error (a CourtsideError-style message that names the file, exit code
!= 0, no traceback, at most 20 lines on stderr), accepted (a plausible result), unclear error (no
traceback, but the file is not named, or a flood of diagnostics), valid input refused, crash
(traceback, signal, hang, memory), wrong result accepted (non-finite or absurd values taken
silently). Besides: data lost (a user file changed by a failed call, or a partial file at a final
name) and files written outside the chosen folder (snapshots of the probe's whole folder tree).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import random
import re
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
CMU_CLIP = REPO.parent / "shared" / "data" / "cmu" / "06_02.bvh"
DEFAULT_BUNDLE = REPO / "presets" / "models" / "default.npz"
PREFIX = "PROBE "
OUTCOMES = ("clean", "ok", "unclear", "refused", "crash", "wrong")


# -- files, snapshots, guards -------------------------------------------------------------------------

def digest(path) -> str | None:
    try:
        return hashlib.sha1(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def snapshot(folder: Path, allowed=()) -> dict:
    """relative path -> (size, mtime) of every file under `folder`, outside the `allowed` folders."""
    allowed = [os.path.realpath(a) for a in allowed]
    out = {}
    for top, dirs, files in os.walk(folder):
        real = os.path.realpath(top)
        if any(real == a or real.startswith(a + os.sep) for a in allowed):
            dirs[:] = []
            continue
        for name in files + [d for d in dirs if os.path.islink(os.path.join(top, d))]:
            p = os.path.join(top, name)
            try:
                st = os.lstat(p)
            except OSError:
                continue
            out[os.path.relpath(p, folder)] = (st.st_size, st.st_mtime_ns)
    return out


class Watch:
    """What a call may not touch: `guard` files never change, `keep` files not when the call fails,
    nothing new or changed under `root` outside the `allowed` folders."""

    def __init__(self, root=None, allowed=(), guard=(), keep=()):
        self.root, self.allowed = root, list(allowed)
        self.guard = {str(p): digest(p) for p in guard}
        self.keep = {str(p): digest(p) for p in keep}
        self.before = snapshot(root, self.allowed) if root else {}

    def check(self, failed: bool) -> tuple[list, list]:
        lost = [p for p, d in self.guard.items() if digest(p) != d]
        if failed:
            lost += [p for p, d in self.keep.items() if digest(p) != d]
        outside = []
        if self.root:
            after = snapshot(self.root, self.allowed)
            outside = sorted(p for p, st in after.items() if self.before.get(p) != st)
        return lost, outside


def strict_json(path) -> str | None:
    """None when `path` is strict JSON (no NaN / Infinity), else what is wrong."""
    def bad(token):
        raise ValueError(f"{token} in the file")
    try:
        json.loads(Path(path).read_text(encoding="utf-8"), parse_constant=bad)
    except (ValueError, OSError, RecursionError) as exc:
        return f"sidecar written is not strict JSON ({str(exc)[:60]})"
    return None


# -- bounded processes ------------------------------------------------------------------------------

@dataclass
class Ran:
    rc: int
    out: str
    err: str
    seconds: float
    peak_mb: float
    killed: str = ""  # "hang > Ns" or "memory > N MB" when we stopped it


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_bounded(cmd, *, timeout: float, mem_mb: float, cwd, env=None) -> Ran:
    """Run `cmd`; kill it past `timeout` seconds or `mem_mb` resident memory. Peak RSS from wait4."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        started = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL)
        killed, peak = "", 0.0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            elapsed = time.perf_counter() - started
            now = rss_mb(proc.pid)
            peak = max(peak, now)
            if not killed and elapsed > timeout:
                killed = f"hang > {timeout:.0f} s"
            elif not killed and now > mem_mb:
                killed = f"memory > {mem_mb:.0f} MB"
            if killed:
                proc.kill()
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)
        seconds = time.perf_counter() - started
        out.seek(0)
        err.seek(0)
        return Ran(proc.returncode, out.read().decode("utf-8", "replace"), err.read().decode("utf-8", "replace"),
                   seconds, max(peak, usage.ru_maxrss / 1024), killed)


def cli_env() -> dict:
    env = dict(os.environ, PYTHONHASHSEED="0")
    env.pop("PYTHONPATH", None)
    return env


def classify_cli(ran: Ran, names) -> tuple[str, str]:
    """(outcome, detail) of a finished command for an input named by any of `names`."""
    err_lines = [line for line in ran.err.splitlines() if line.strip()]
    if ran.killed:
        return "crash", ran.killed
    if ran.rc < 0:
        return "crash", f"signal {-ran.rc}"
    if "Traceback (most recent call last)" in ran.err:
        return "crash", "traceback: " + (err_lines[-1][:160] if err_lines else "")
    if ran.rc != 0:
        first = err_lines[0][:200] if err_lines else f"exit {ran.rc}, nothing on stderr"
        if len(err_lines) > 20:
            return "unclear", f"{len(err_lines)} lines on stderr; first: {first}"
        if any(n and n in ran.err for n in names):
            return "clean", first
        return "unclear", "file not named: " + first
    return "ok", ""


# -- workers: many inputs in one process, restarted after a crash ---------------------------------

def run_worker(ctx, kind: str, cases: list[dict], *, per_case: float, mem_mb: float, bpy: bool = False) -> list[dict]:
    """Results (one dict per case, in order) of `--worker kind` over `cases`."""
    results: list[dict | None] = [None] * len(cases)
    start = 0
    env = cli_env()
    if bpy:
        env["BLENDER_USER_RESOURCES"] = str(ctx.blender_user)
    while start < len(cases):
        todo = ctx.work / f"{kind}_{start}.json"
        todo.write_text(json.dumps(cases[start:]))
        proc = subprocess.Popen([sys.executable, str(Path(__file__)), "--worker", kind, str(todo)], cwd=ctx.cwd,
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        current, deadline, buffer, tail, why = start, time.monotonic() + per_case + 30, b"", [], ""
        while True:
            if time.monotonic() > deadline:
                why = f"hang > {per_case:.0f} s"
            elif rss_mb(proc.pid) > mem_mb:
                why = f"memory > {mem_mb:.0f} MB"
            if why:
                proc.kill()
                break
            if not sel.select(timeout=0.05):
                if proc.poll() is not None:
                    break
                continue
            chunk = os.read(proc.stdout.fileno(), 65536)
            if not chunk:
                break
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for raw in lines:
                line = raw.decode("utf-8", "replace")
                tail = (tail + [line])[-6:]
                if line.startswith(PREFIX + "START "):
                    current = start + int(line.split()[2])
                    deadline = time.monotonic() + per_case
                elif line.startswith(PREFIX + "RESULT "):
                    result = json.loads(line[len(PREFIX + "RESULT "):])
                    results[start + result.pop("i")] = result
        rc = proc.wait()
        sel.close()
        if all(r is not None for r in results[start:]):
            break
        if results[current] is None:
            why = why or (f"signal {-rc}" if rc < 0 else f"worker exited {rc}: {' | '.join(tail)[-200:]}")
            results[current] = {"outcome": "crash", "detail": why, "lost": [], "outside": []}
        start = current + 1
    return results


def _exception_outcome(exc: BaseException, case: dict) -> tuple[str, str]:
    from addon.core.errors import CourtsideError

    name = Path(case.get("name_in_error") or case["path"]).name
    text = str(exc)
    if isinstance(exc, OpError):
        if "Traceback" in text or "Location:" in text or "Python:" in text:
            lines = [l for l in text.strip().splitlines() if l.strip() and not l.startswith("Location:")]
            return "crash", "operator traceback: " + (lines[-1][:160] if lines else text[:160])
        return ("clean" if name in text else "unclear"), text.strip()[:200]
    if isinstance(exc, CourtsideError):
        return ("clean" if name in text else "unclear"), text[:200]
    where = traceback.extract_tb(exc.__traceback__)[-1]
    return "crash", f"{type(exc).__name__}: {text[:120]} ({Path(where.filename).name}:{where.lineno})"


class OpError(Exception):
    """A bpy.ops call that raised (its report text, or Blender's traceback text)."""


def worker_main(kind: str, todo: Path) -> None:
    import probe_workers as workers

    cases = json.loads(todo.read_text())
    fn = workers.setup(kind)
    for i, case in enumerate(cases):
        print(f"{PREFIX}START {i}", flush=True)
        watch = Watch(case.get("root"), case.get("allowed", ()), case.get("guard", ()), case.get("keep", ()))
        try:
            problem = fn(case)
            outcome, detail = ("wrong", problem) if problem else ("ok", "")
        except BaseException as exc:  # noqa: BLE001 - every exception is an outcome here
            if isinstance(exc, KeyboardInterrupt):
                raise
            outcome, detail = _exception_outcome(exc, case)
        lost, outside = watch.check(failed=outcome not in ("ok", "wrong"))
        lost += case.get("_lost_extra", [])
        print(PREFIX + "RESULT " + json.dumps({"i": i, "outcome": outcome, "detail": detail, "lost": lost,
                                               "outside": outside}), flush=True)


# -- the tally ----------------------------------------------------------------------------------------

@dataclass
class Row:
    probe: str
    path: str
    counts: dict = field(default_factory=lambda: dict.fromkeys(OUTCOMES + ("lost", "outside", "tried"), 0))
    examples: dict = field(default_factory=dict)
    note: str = ""

    def add(self, label: str, outcome: str, detail: str = "", valid=False, lost=(), outside=()):
        if valid is True and outcome in ("clean", "unclear"):
            outcome = "refused"
        if valid is False and outcome == "ok":
            outcome, detail = "wrong", detail or "accepted an invalid input"
        self.counts["tried"] += 1
        self.counts[outcome] += 1
        kinds = [outcome] if outcome not in ("clean", "ok") else []
        if lost:
            self.counts["lost"] += 1
            kinds.append("lost")
            detail = f"{detail}; changed: {', '.join(Path(p).name for p in lost)[:120]}"
        if outside:
            self.counts["outside"] += 1
            kinds.append("outside")
            detail = f"{detail}; wrote {', '.join(outside)[:160]}"
        for k in kinds:
            self.examples.setdefault(k, []).append(f"{label!r}: {detail}".replace("\n", " "))

    def extend(self, cases, results):
        for case, r in zip(cases, results):
            self.add(case["label"], r["outcome"], r["detail"], case.get("valid", False), r["lost"], r["outside"])


@dataclass
class Ctx:
    quick: bool
    rnd: random.Random
    base: Path
    root: Path
    cwd: Path
    work: Path
    blender_user: Path
    rows: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def n(self, full: int, quick: int) -> int:
        return quick if self.quick else full

    def pick(self, items: list, full: int, quick: int) -> list:
        """`full` or `quick` of `items`, evenly spread (the valid ones always among them)."""
        n = min(len(items), self.n(full, quick))
        chosen = {round(k * (len(items) - 1) / max(n - 1, 1)) for k in range(n)}
        chosen |= {k for k, it in enumerate(items) if _is_valid(it)}
        return [it for k, it in enumerate(items) if k in chosen]

    def row(self, probe, path, note="") -> Row:
        self.rows.append(Row(probe, path, note=note))
        return self.rows[-1]

    def cli(self, args, *, timeout=90.0, mem_mb=3000.0) -> Ran:
        return run_bounded([sys.executable, "-m", "courtside", *map(str, args)], timeout=timeout, mem_mb=mem_mb,
                           cwd=self.cwd, env=cli_env())


def _is_valid(item) -> bool:
    if isinstance(item, dict):
        return item.get("valid") is True
    if isinstance(item, tuple):
        return item[-1] is True
    return getattr(item, "valid", None) is True


def cli_case(ctx: Ctx, row: Row, label: str, args, names, *, valid=False, accept=None, allowed=(), guard=(),
             keep=(), timeout=90.0, mem_mb=3000.0) -> Ran:
    """One command on one input, judged and added to `row`. `accept(ran)` -> a problem or None."""
    watch = Watch(ctx.root, allowed, guard, keep)
    ran = ctx.cli(args, timeout=timeout, mem_mb=mem_mb)
    outcome, detail = classify_cli(ran, [str(n) for n in names])
    if outcome == "ok" and accept is not None:
        problem = accept(ran)
        if problem:
            outcome, detail = "wrong", problem
    lost, outside = watch.check(failed=outcome not in ("ok", "wrong"))
    row.add(label, outcome, detail, valid, lost, outside)
    return ran


def write_table(ctx: Ctx, path: Path, seconds: float, seed: int) -> str:
    cols = ("tried", "clean", "ok", "unclear", "refused", "crash", "wrong", "lost", "outside")
    heads = ("inputs tried", "clean errors", "accepted (valid result)", "unclear errors", "valid input refused",
             "crashes", "wrong results accepted", "data lost", "files written outside")
    lines = [
        "# Reliability: hostile inputs through the real product paths",
        "",
        "Produced by `python benchmarks/probe_reliability.py" + (" --quick" if ctx.quick else "")
        + f" --seed {seed}` (every input is generated from the seed in a temporary folder; ../shared is only "
        f"read). Run {time.strftime('%Y-%m-%d %H:%M')} on {platform.node() or 'this machine'} "
        f"({os.cpu_count()} cores, Python {platform.python_version()}), {seconds:.0f} s in all.",
        "",
        "Columns: *clean error* = a message naming the file, exit code != 0 (or the operator cancelled with an "
        "error report), no Python traceback, at most 20 lines on stderr; *accepted* = a plausible result; "
        "*unclear* = no traceback, but the file is not named or the message drowns in diagnostics; "
        "*crashes* = a traceback, a signal, a hang past the bound or memory past the bound (target 0); "
        "*wrong results accepted* = non-finite or absurd values taken silently, or an invalid input accepted "
        "(target 0); *data lost* = a user file (mocap, sidecar, the previous version of an output, the scene's "
        "network record) changed by a failed call, or a partial file at a final name (target 0); *files written "
        "outside* = a new or changed file anywhere in the probe's folder tree outside the chosen folder "
        "(target 0).",
        "",
        "| probe | path | " + " | ".join(heads) + " |",
        "|---|---|" + "---:|" * len(cols),
    ]
    for r in ctx.rows:
        cells = [str(r.counts[c]) if r.counts["tried"] else "-" for c in cols]
        lines.append(f"| {r.probe} | {r.path} | " + " | ".join(cells) + " |")
    lines += ["", "## Notes and failing inputs", ""]
    for r in ctx.rows:
        bad = {k: v for k, v in r.examples.items() if k in ("crash", "wrong", "lost", "outside", "refused", "unclear")}
        if not (r.note or bad):
            continue
        lines.append(f"- **{r.probe}, {r.path}**" + (f": {r.note}" if r.note else ""))
        for kind, items in bad.items():
            shown = "; ".join(items[:3]) + (f" (and {len(items) - 3} more)" if len(items) > 3 else "")
            lines.append(f"  - {kind} ({len(items)}): {shown}".replace("|", "\\|"))
    for title, text in ctx.extra.items():
        lines += ["", f"## {title}", "", text]
    text = "\n".join(lines) + "\n"
    if path is not None:
        path.write_text(text)
    return text


def main(argv=None) -> int:
    from probe_cases import PROBES

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few inputs per probe (about a minute or two)")
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--only", nargs="+", choices=[name for name, _ in PROBES], help="run only these probes")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "reliability.md")
    parser.add_argument("--no-write", action="store_true", help="print the table, do not write docs/reliability.md")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args(argv)
    if not CMU_CLIP.is_file():
        print(f"probe: {CMU_CLIP} is missing", file=sys.stderr)
        return 1
    base = Path(tempfile.mkdtemp(prefix="courtside_probe_"))
    ctx = Ctx(args.quick, random.Random(args.seed), base, base / "root", base / "root" / "cwd", base / "work",
              base / "blender_user")
    for d in (ctx.cwd, ctx.work, ctx.blender_user):
        d.mkdir(parents=True)
    started = time.perf_counter()
    try:
        for name, probe in PROBES:
            if args.only and name not in args.only:
                continue
            t = time.perf_counter()
            print(f"probe {name} ...", flush=True)
            try:
                probe(ctx)
            except Exception:  # a bug of the probe itself: say so in the table, run the others
                ctx.row(name, "(the probe itself failed)", note=traceback.format_exc().strip().splitlines()[-1])
                traceback.print_exc()
            print(f"probe {name}: {time.perf_counter() - t:.0f} s", flush=True)
    finally:
        text = write_table(ctx, None if args.no_write or args.only else args.out, time.perf_counter() - started,
                           args.seed)
        print(text)
        if args.keep:
            print(f"kept {base}")
        else:
            shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":  # run as the module, so the probe modules share its classes
    import probe_reliability

    if len(sys.argv) == 4 and sys.argv[1] == "--worker":
        probe_reliability.worker_main(sys.argv[2], Path(sys.argv[3]))
    else:
        sys.exit(probe_reliability.main())
