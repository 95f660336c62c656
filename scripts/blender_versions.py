#!/usr/bin/env python3.11
"""Run the Blender tests against several Blender versions, one venv per version.

    python3.11 scripts/blender_versions.py            # 4.2 LTS, 4.5 LTS and 5.0
    python3.11 scripts/blender_versions.py 4.2        # one version
    python3.11 scripts/blender_versions.py 4.5 -- -k bake -x   # after --: extra pytest arguments

Each venv lives in `.venv-blender/<bpy version>/` inside the clone (git-ignored; pip's cache
goes to `.venv-blender/pip-cache/`, so nothing is written outside the clone) and holds that `bpy`
wheel plus the project's other pins from pyproject.toml (numpy 1.26.4 suits every bpy here). A
venv is reused while its requirements are unchanged. The tests run are the ones marked
`blender` (they import bpy or run Blender's own tools): `pytest -m blender`. The script prints
one line per version and exits 1 when any version failed. Standard library only.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# The latest patch of each line on PyPI (for Python 3.11) when this was written.
VERSIONS = {"4.2": "4.2.23", "4.5": "4.5.18", "5.0": "5.0.1"}
# pyproject's own numpy pin; bpy 4.5 asks numpy>=1.26,<2 and 4.2 leaves it open (Blender 4.2
# itself ships numpy 1.26), so one pin fits all three.
PYTEST_SELECTION = ["-m", "blender", "tests"]


def requirements(bpy_version: str) -> list[str]:
    """pyproject's dependencies and dev extras, with bpy pinned to `bpy_version`."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    pins = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    named = [p for p in pins if re.split(r"[=<>!~ \[]", p, maxsplit=1)[0].lower() != "bpy"]
    return [f"bpy=={bpy_version}", *named]


def venv_python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")


def ensure_venv(venv: Path, wanted: list[str], cache: Path, log) -> None:
    """Create `venv` with `wanted` installed, unless it already holds exactly that."""
    stamp = venv / "courtside-requirements.txt"
    text = "\n".join(wanted) + "\n"
    if stamp.is_file() and stamp.read_text() == text and venv_python(venv).is_file():
        log(f"  reusing {venv}")
        return
    if venv.exists():
        shutil.rmtree(venv)
    log(f"  creating {venv}: {' '.join(wanted)}")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    env = dict(os.environ, PIP_CACHE_DIR=str(cache))
    subprocess.run([str(venv_python(venv)), "-m", "pip", "install", "-q", *wanted], check=True, env=env)
    stamp.write_text(text)  # last, so an interrupted install is redone next time


def summary_counts(output: str) -> str:
    """pytest's last summary line ("12 passed, 1 failed in 80.1s"), without the time."""
    lines = [line for line in output.splitlines() if re.search(r"\b(passed|failed|error|no tests ran)\b", line)]
    if not lines:
        return "no pytest summary"
    return re.sub(r"\s+in [\d.]+s.*$", "", lines[-1].strip("= ").strip())


def run_version(line: str, args, log) -> dict:
    bpy_version = VERSIONS[line]
    venv = args.cache_dir / bpy_version
    result = {"line": line, "bpy": bpy_version, "install_s": 0.0, "tests_s": 0.0, "ok": False}
    start = time.perf_counter()
    try:
        ensure_venv(venv, requirements(bpy_version), args.cache_dir / "pip-cache", log)
    except subprocess.CalledProcessError as exc:
        result["counts"] = f"venv set-up failed ({exc})"
        return result
    result["install_s"] = time.perf_counter() - start
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["VIRTUAL_ENV"] = str(venv)
    env["PATH"] = f"{venv_python(venv).parent}{os.pathsep}{env.get('PATH', '')}"
    command = [str(venv_python(venv)), "-m", "pytest", "-q", "-p", "no:cacheprovider", *PYTEST_SELECTION,
               *args.pytest_args]
    log(f"  {' '.join(command[2:])}")
    start = time.perf_counter()
    # Output goes to the terminal as it comes and is kept for the summary line.
    process = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    kept = []
    for text in process.stdout:
        sys.stdout.write(text)
        kept.append(text)
    process.wait()
    result["tests_s"] = time.perf_counter() - start
    result["counts"] = summary_counts("".join(kept))
    result["ok"] = process.returncode == 0
    return result


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("versions", nargs="*", default=list(VERSIONS), choices=list(VERSIONS),
                        help="Blender lines to test (default: all)")
    parser.add_argument("--cache-dir", type=Path, default=REPO / ".venv-blender",
                        help="folder for the venvs and pip's cache (default: .venv-blender in the clone)")
    args = parser.parse_args(argv)
    args.pytest_args = extra
    args.cache_dir = args.cache_dir.resolve()
    if sys.version_info[:2] != (3, 11):
        print(f"blender_versions: the bpy wheels need Python 3.11, this is {sys.version.split()[0]}", file=sys.stderr)
        return 2

    def log(message):
        print(message, flush=True)

    results = []
    for line in dict.fromkeys(args.versions):
        log(f"== Blender {line} (bpy {VERSIONS[line]})")
        results.append(run_version(line, args, log))

    log("\n== Blender versions summary")
    for r in results:
        status = "PASS" if r["ok"] else "FAIL"
        log(f"  {status}  Blender {r['line']:<4} bpy {r['bpy']:<7} {r['counts']}; "
            f"tests {r['tests_s']:.0f} s, set-up {r['install_s']:.0f} s")
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
