"""The probes of `probe_reliability.py`: each makes its inputs and sends them down every product path."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import probe_inputs as gen
import probe_reliability as pr


def _worker_cases(ctx, cases, folder_of=lambda c: Path(c.path).parent, valid=..., **extra) -> list[dict]:
    return [dict(label=c.label, path=c.path, valid=c.valid if valid is ... else valid, root=str(ctx.root),
                 allowed=[str(folder_of(c))], guard=[c.path], **extra) for c in cases]


_NUMBER = r"([-+0-9.eEinfa]+)"


def inspect_problem(ran) -> str | None:
    """Plausibility of `courtside inspect` text output."""
    for pattern, low, high, what in ((rf"at {_NUMBER} fps", 1, 10_000, "fps"),
                                     (rf"standing height {_NUMBER} m", 0.05, 10, "standing height"),
                                     (rf"unit scale {_NUMBER} ", 1e-9, 1e6, "unit scale")):
        for text in re.findall(pattern, ran.out):
            try:
                value = float(text)
            except ValueError:
                return f"{what} '{text}' printed"
            if not low <= value <= high:
                return f"{what} {value:g} accepted"
    return None


def analyze_problem(side_file: Path):
    def check(ran):
        if re.search(r"\b(nan|inf)\b", ran.out, re.I):
            return "NaN / inf in the printed analysis"
        return pr.strict_json(side_file) if side_file.exists() else None
    return check


def bvh_problem(path: Path):
    def check(ran):
        from addon.core.bvh import read_bvh
        import numpy as np

        motion = read_bvh(path).motion
        if not np.isfinite(motion).all() or np.abs(motion).max() > 1e4:
            return f"motion with values up to {np.abs(motion).max():.3g} written"
        return None
    return check


# -- BVH -------------------------------------------------------------------------------------------

def probe_bvh(ctx):
    base = gen.base_bvh(pr.CMU_CLIP, 240)  # analysis needs a little over one second
    malformed = gen.malformed_bvh(ctx.root / "bvh_malformed", base, ctx.n(160, 30), ctx.rnd)
    absurd = gen.absurd_bvh(ctx.root / "bvh_absurd", base)
    for title, cases, valid, n_cli, n_bpy, deep in (
            ("malformed BVH", malformed, None, (40, 8), (40, 8), False),
            ("absurd BVH", absurd, ..., (len(absurd), len(absurd)), (len(absurd), 8), True)):
        folder = Path(cases[0].path).parent
        wc = _worker_cases(ctx, cases, valid=valid, analyze=deep)
        ctx.row(title, "core load_clip" + (" + analyze_clip" if deep else "")).extend(
            wc, pr.run_worker(ctx, "core_clip", wc, per_case=40, mem_mb=3000))
        row = ctx.row(title, "`courtside inspect`")
        for w in ctx.pick(wc, *n_cli):
            pr.cli_case(ctx, row, w["label"], ["inspect", w["path"]], [Path(w["path"]).name], valid=w["valid"],
                        accept=inspect_problem, allowed=[folder], guard=[w["path"]], timeout=40)
        row = ctx.row(title, "`courtside analyze`")
        for n, w in enumerate(ctx.pick(wc, *(n_cli if deep else (20, 5)))):
            side = ctx.root / "analyze_out" / f"{folder.name}_{n}"
            pr.cli_case(ctx, row, w["label"], ["analyze", w["path"], "--sidecar-dir", side], [Path(w["path"]).name],
                        valid=w["valid"], accept=analyze_problem(side / (Path(w["path"]).stem + ".courtside.json")),
                        allowed=[folder, side], guard=[w["path"]], timeout=60)
        bc = ctx.pick(wc, *n_bpy)
        ctx.row(title, "Blender import operator" + (" + Analyse Clip operator" if deep else "")).extend(
            bc, pr.run_worker(ctx, "bpy_import", bc, per_case=90, mem_mb=4000, bpy=True))


def probe_fbx(ctx):
    base = gen.base_bvh(pr.CMU_CLIP, 40)
    cases = gen.fbx_junk(ctx.root / "fbx", base, ctx.n(36, 9), ctx.rnd)
    wc = _worker_cases(ctx, cases)
    ctx.row("FBX junk", "Blender import operator (Blender's FBX importer)").extend(
        wc, pr.run_worker(ctx, "bpy_import", wc, per_case=90, mem_mb=4000, bpy=True))
    row = ctx.row("FBX junk", "`courtside import`")
    for c in cases[:ctx.n(6, 2)]:
        pr.cli_case(ctx, row, c.label, ["import", c.path], [Path(c.path).name], allowed=[Path(c.path).parent],
                    guard=[c.path], timeout=90)


# -- model bundles ---------------------------------------------------------------------------------

def probe_bundles(ctx):
    marker = ctx.root / "marker_pickle_was_executed"
    cases = gen.bundles(ctx.root / "bundles", pr.DEFAULT_BUNDLE, marker, ctx.rnd)
    wc = _worker_cases(ctx, cases, marker=str(marker))
    ctx.row("model bundles", "core load_bundle").extend(
        wc, pr.run_worker(ctx, "core_bundle", wc, per_case=40, mem_mb=3000))
    row = ctx.row("model bundles", "`courtside synthesize --model`")
    out = ctx.root / "synth_out"
    out.mkdir()
    for n, c in enumerate(ctx.pick(cases, len(cases), 12)):
        target = out / f"s{n}.bvh"
        pr.cli_case(ctx, row, c.label, ["synthesize", "--model", c.path, "--controls", "showcase", "--seconds",
                                        "0.5", "--out", target, "--quiet"], [Path(c.path).name], valid=c.valid,
                    accept=bvh_problem(target), allowed=[out, Path(c.path).parent], guard=[c.path], timeout=60)
        if marker.exists():
            row.note += f" SECURITY: the pickle in '{c.label}' was executed."
            marker.unlink()
    bc = ctx.pick(wc, len(wc), 12)
    row = ctx.row("model bundles", "Blender Load Network operator")
    row.extend(bc, pr.run_worker(ctx, "bpy_network", bc, per_case=60, mem_mb=4000, bpy=True))
    row.note = ("data lost here also counts a failed load that changed the scene's network record " + row.note).strip()


# -- sidecars --------------------------------------------------------------------------------------

def probe_sidecars(ctx):
    from addon.core.analysis import analyze_clip, sidecar_with_analysis
    from addon.core.contacts import ContactSettings
    from addon.core.library import load_clip
    from addon.core.sidecar import new_sidecar

    src = ctx.work / "sidecar_base" / "clip.bvh"
    src.parent.mkdir(parents=True)
    src.write_text(gen.base_bvh(pr.CMU_CLIP, 240))
    settings = ContactSettings()
    good = json.loads(json.dumps(sidecar_with_analysis(new_sidecar(src), analyze_clip(load_clip(src, use_sidecar=False),
                                                                                       None, settings), settings)))
    items = gen.sidecar_texts(good, ctx.rnd, ctx.n(16, 4))

    def place(path_name, n, text):
        folder = ctx.root / "sidecars" / path_name / str(n)
        folder.mkdir(parents=True)
        shutil.copy(src, folder / "clip.bvh")
        (folder / "clip.courtside.json").write_text(text, encoding="utf-8", errors="surrogateescape")
        return folder / "clip.bvh", folder / "clip.courtside.json"

    def worker_list(path_name, count, **extra):
        out = []
        for n, (label, text, valid) in enumerate(ctx.pick(items, *count)):
            mocap, side = place(path_name, n, text)
            out.append(dict(label=label, path=str(mocap), valid=valid, root=str(ctx.root), allowed=[str(mocap.parent)],
                            guard=[str(mocap)], keep=[str(side)], name_in_error=str(side), **extra))
        return out

    def named(case):
        return [Path(case["name_in_error"]).name, "clip.courtside.json", "clip.bvh"]

    wc = worker_list("core", (len(items), len(items)), analyze=True)
    ctx.row("sidecars", "core load_clip + analyze_clip").extend(
        wc, pr.run_worker(ctx, "core_clip", wc, per_case=60, mem_mb=3000))
    for name, args_of, count, accept_of in (
            ("`courtside inspect`", lambda c: ["inspect", c["path"]], (len(items), 10), lambda c: inspect_problem),
            ("`courtside analyze`", lambda c: ["analyze", c["path"]], (len(items), 8),
             lambda c: analyze_problem(Path(c["name_in_error"])))):
        row = ctx.row("sidecars", name)
        for c in worker_list(name.strip("`").split()[1], count):
            pr.cli_case(ctx, row, c["label"], args_of(c), named(c), valid=c["valid"], accept=accept_of(c),
                        allowed=c["allowed"], guard=c["guard"], keep=c["keep"], timeout=60)
    bc = worker_list("blender", (len(items), 10), analyze=True)
    ctx.row("sidecars", "Blender import + Analyse Clip operators").extend(
        bc, pr.run_worker(ctx, "bpy_import", bc, per_case=90, mem_mb=4000, bpy=True))


# -- hostile names ---------------------------------------------------------------------------------

def probe_names(ctx):
    absolute = ctx.root / "abs"
    absolute.mkdir()
    names = gen.hostile_names(absolute)
    presets = ctx.root / "presets_in"
    presets.mkdir()
    files = []
    for n, name in enumerate(names):
        files.append(presets / f"c{n:02d}.json")
        files[-1].write_text(gen.control_preset(name))

    def out_of(kind, n):
        return ctx.root / f"names_{kind}" / str(n) / "a" / "b" / "out"

    def label(name):
        return repr(name)[1:-1] or "(empty)"

    demo_pick = {"../../escaped", str(absolute / "abs_escaped"), "a/b", "..\\..\\escaped_bs", "\x00", "", "..",
                 "ok_name"}
    for kind, args_of, pick in (
            ("bake", lambda f, o: ["bake", "--controls", f, "--seconds", "0.2", "--out", o, "--quiet"], names),
            ("bake_single", lambda f, o: ["bake", "--controls", f, "--seconds", "0.2", "--single", o / "all.usda",
                                          "--quiet"], names[:ctx.n(len(names), 5)]),
            ("demo", lambda f, o: ["demo", "--controls", f, "--seconds", "0.2", "--out", o, "--no-render"],
             [n for n in names if n in demo_pick][:ctx.n(8, 2)])):
        row = ctx.row("control presets with hostile names",
                      {"bake": "`courtside bake --out`", "bake_single": "`courtside bake --single`",
                       "demo": "`courtside demo --out`"}[kind])
        for n, name in enumerate(names):
            if name not in pick:
                continue
            out = out_of(kind, n)
            out.mkdir(parents=True)
            pr.cli_case(ctx, row, label(name), args_of(files[n], out), [files[n].name], valid=None, allowed=[out],
                        guard=[files[n]], timeout=120 if kind == "demo" else 60)
    usable = [(n, name) for n, name in enumerate(names) if "\x00" not in name]  # Blender strings hold no NUL
    bc = [dict(label=label(name), path=str(presets / f"style{n}.json"), name=name, out=str(out_of("style", n)),
               valid=None, root=str(ctx.root), allowed=[str(out_of("style", n))], name_in_error=name or "name")
          for n, name in usable]
    row = ctx.row("style presets with hostile names", "Blender Save Style Preset operator",
                  note="names with NUL are left out: a Blender string property cannot hold one")
    row.extend(bc, pr.run_worker(ctx, "bpy_style", bc, per_case=60, mem_mb=4000, bpy=True))


# -- killed mid-write ------------------------------------------------------------------------------

WRITER = r'''
import itertools, sys
from pathlib import Path
kind, target, clip, mode = sys.argv[1:5]
target = Path(target)
if kind == "usd":
    from addon.core.library import load_clip
    from addon.core.take import Take
    from addon.exporters.usd_skel import write_usd
    c = load_clip(clip)
    takes = [Take("take", c.skeleton, c.rotations[:n], c.translations[:n], c.fps) for n in (30, 60, 120)]
    def write(k, path): write_usd(path, [takes[k]], overwrite=True)
else:
    from addon.core.sidecar import write_sidecar
    datas = [{"labels": {"segments": [{"label": "dribble", "start": k, "end": k + 1}] * (4000 * (k + 1))}}
             for k in range(3)]
    def write(k, path): write_sidecar(path, datas[k])
if mode.startswith("ref:"):
    for k in range(3):
        write(k, Path(mode[4:]) / f"ref{k}{target.suffix}")
    sys.exit(0)
print("READY", flush=True)
if mode == "once":
    write(1, target)
    sys.exit(0)
for k in itertools.cycle((1, 2)):
    write(k, target)
'''


def probe_kills(ctx):
    clip = ctx.work / "kill_clip.bvh"
    clip.write_text(gen.base_bvh(pr.CMU_CLIP, 480))
    env = pr.cli_env()
    for kind, name, count, delay in (("usd", "take.usda", ctx.n(32, 6), 1.0), ("sidecar", "clip.courtside.json",
                                                                            ctx.n(100, 12), 0.3)):
        folder, refs = ctx.root / f"kill_{kind}", ctx.work / f"refs_{kind}"
        folder.mkdir()
        refs.mkdir()
        target = folder / name
        subprocess.run([sys.executable, "-c", WRITER, kind, str(target), str(clip), f"ref:{refs}"], cwd=ctx.cwd,
                       env=env, check=True, timeout=120)
        known = {pr.digest(p): p.name for p in refs.iterdir()}
        shutil.copy(refs / f"ref0{target.suffix}", target)
        row = ctx.row("exports killed mid-write", f"SIGKILL of a process writing {kind} over an old file")
        left, most = 0, 0
        for k in range(count):
            watch = pr.Watch(ctx.root, [folder, ctx.cwd])
            proc = subprocess.Popen([sys.executable, "-c", WRITER, kind, str(target), str(clip), "loop"], cwd=ctx.cwd,
                                    env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            ready = proc.stdout.readline().strip() == "READY"
            wait = ctx.rnd.uniform(0.02, delay)
            time.sleep(wait)
            proc.kill()
            err = proc.communicate()[1]
            final = known.get(pr.digest(target))
            litter = [p.name for p in folder.iterdir() if p.name != name]
            left += bool(litter)
            most = max(most, len(litter))
            outcome = "ok" if ready else "crash"
            lost = [] if final else [f"{name} is neither the old nor a new version"]
            row.add(f"kill #{k} after {wait:.2f} s", outcome, "" if ready else err[-200:], None, lost,
                    watch.check(False)[1])
        subprocess.run([sys.executable, "-c", WRITER, kind, str(target), str(clip), "once"], cwd=ctx.cwd, env=env,
                       stdout=subprocess.DEVNULL, timeout=120)
        after = [p.name for p in folder.iterdir() if p.name != name]
        row.note = (f"{left} of {count} kills left temporary files next to the target (at most {most} at once); "
                    f"after one more complete write to the same target {len(after)} remain (target 0)"
                    + (f": {', '.join(after[:3])}" if after else ""))


# -- a full file system ----------------------------------------------------------------------------

def probe_full_fs(ctx):
    mnt = ctx.root / "fullfs"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if res.returncode != 0:
        ctx.row("full file system", "tmpfs of 256 KiB",
                note=f"not run: this machine does not allow the mount ({(res.stderr or res.stdout).strip()[:120]})")
        return
    try:
        src = ctx.work / "fullfs_src" / "clip.bvh"
        src.parent.mkdir()
        src.write_text(gen.base_bvh(pr.CMU_CLIP, 240))
        olds = {"clip.courtside.json": '{"format": "courtside-sidecar", "version": 1}\n', "old.usda": "#usda 1.0\n",
                "x.bvh": "old\n", "lib.blend": "old\n", "w.json": "old\n", "b.npz": "old\n"}
        for fname, text in olds.items():
            (mnt / fname).write_text(text)
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            while True:
                os.write(fd, b"\0" * 4096)
        except OSError:
            pass
        finally:
            os.close(fd)
        keep = [mnt / f for f in olds]
        row = ctx.row("full file system", "`courtside` commands writing into a full 256 KiB tmpfs")
        commands = [
            ("analyze --sidecar-dir", ["analyze", src, "--sidecar-dir", mnt], "clip.courtside.json"),
            ("synthesize --out", ["synthesize", "--controls", "showcase", "--seconds", "3", "--out", mnt / "x.bvh"],
             "x.bvh"),
            ("bake --single --overwrite", ["bake", "--controls", "crossover", "--seconds", "1", "--single",
                                           mnt / "old.usda", "--overwrite", "--quiet"], "old.usda"),
            ("bake --out (new folder)", ["bake", "--controls", "crossover", "--seconds", "1", "--out", mnt / "bake",
                                         "--quiet"], "bake"),
            ("import --blend", ["import", src, "--blend", mnt / "lib.blend", "--no-sidecars"], "lib.blend"),
        ]
        if not ctx.quick:
            commands.append(("demo --out", ["demo", "--seconds", "1", "--out", mnt / "demo", "--no-render"], "demo"))
        for label, args, target in commands:
            pr.cli_case(ctx, row, label, args, [target], valid=False, allowed=[], guard=[src], keep=keep, timeout=120)
        wc = [dict(label=f"core {w}", path=str(mnt / f), writer=w, clip=str(src), bundle=str(pr.DEFAULT_BUNDLE),
                   valid=False, root=str(ctx.root), allowed=[], keep=[str(p) for p in keep])
              for w, f in (("sidecar", "clip.courtside.json"), ("text", "w.json"), ("usd", "old.usda"),
                           ("bundle", "b.npz"))]
        ctx.row("full file system", "core atomic writers (sidecar, text, USD, bundle)").extend(
            wc, pr.run_worker(ctx, "core_write", wc, per_case=60, mem_mb=3000))
        litter = sorted(p.name for p in mnt.iterdir() if p.name not in olds and p.name != "filler")
        row.note = ("'files written outside' counts anything left in the full file system besides the old files "
                    f"(here: {', '.join(litter) or 'nothing'})")
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


# -- big files -------------------------------------------------------------------------------------

def probe_big(ctx):
    target_mb = ctx.n(50, 8)
    lines = pr.CMU_CLIP.read_text().splitlines()
    ft = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    head, motion = lines[:ft + 1], [line for line in lines[ft + 1:] if line.strip()]
    block = "\n".join(motion) + "\n"
    repeats = max(1, int(target_mb * 2 ** 20 / len(block)) + 1)
    frames, channels = len(motion) * repeats, len(motion[0].split())
    head[ft - 1] = f"Frames: {frames}"
    path = ctx.root / "big" / "big.bvh"
    path.parent.mkdir()
    with open(path, "w") as f:
        f.write("\n".join(head) + "\n")
        for _ in range(repeats):
            f.write(block)
    size_mb = path.stat().st_size / 2 ** 20
    motion_mb = frames * channels * 4 / 2 ** 20
    row = ctx.row("big files", f"a {size_mb:.0f} MB BVH (06_02 tiled: {frames:,} frames, {channels} channels)")
    out = ctx.root / "big_out"
    small = ctx.work / "small.bvh"
    small.write_text(gen.base_bvh(pr.CMU_CLIP, 240))
    base_run = ctx.cli(["inspect", small], timeout=60)  # what the interpreter and its imports take alone
    timings = [f"| `courtside inspect` of a 240-frame clip (baseline) | {base_run.seconds:.1f} | "
               f"{base_run.peak_mb:,.0f} | - | {'ok' if base_run.rc == 0 else base_run.rc} |"]
    for label, args, timeout in (
            ("`courtside inspect`", ["inspect", path], ctx.n(180, 90)),
            ("`courtside import`", ["import", path, "--no-sidecars"], ctx.n(240, 120)),
            ("`courtside analyze --dry-run`", ["analyze", path, "--dry-run"], ctx.n(180, 90))):
        ran = pr.cli_case(ctx, row, label, args, [path.name], valid=True, allowed=[path.parent, out],
                          guard=[path], timeout=timeout, mem_mb=8000)
        result = ran.killed or ("ok" if ran.rc == 0 else f"exit {ran.rc}")
        timings.append(f"| {label} | {ran.seconds:.1f} | {ran.peak_mb:,.0f} | {ran.peak_mb / motion_mb:.1f}x | "
                       f"{result} |")
    ctx.extra["Big files"] = "\n".join([
        f"{size_mb:.0f} MB BVH, {frames:,} frames x {channels} channels: the motion's own float32 size is "
        f"{motion_mb:.0f} MB. Peak resident memory from wait4 (ru_maxrss), the interpreter and its imports "
        f"included (the baseline row); bounds: {ctx.n(180, 90)}-{ctx.n(240, 120)} s, 8 GB. The machine was shared "
        "with other work, so the seconds are upper bounds.",
        "", "| path | seconds | peak RSS MB | peak / float32 motion | result |", "|---|---:|---:|---:|---|",
        *timings])


PROBES = [("bvh", probe_bvh), ("fbx", probe_fbx), ("bundles", probe_bundles), ("sidecars", probe_sidecars),
          ("names", probe_names), ("kills", probe_kills), ("fullfs", probe_full_fs), ("big", probe_big)]
