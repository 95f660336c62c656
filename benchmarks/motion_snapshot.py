"""Record the motion of fixed performances, and compare two recordings frame by frame.

A guard for refactors that must not change the motion: record before, record after, compare.

    python benchmarks/motion_snapshot.py record before.npz
    python benchmarks/motion_snapshot.py record after.npz
    python benchmarks/motion_snapshot.py compare before.npz after.npz   # exit 1 beyond tolerance

What is recorded (the default network, all deterministic):
- `showcase`: the shipped showcase control preset, 14 s, no style, and `showcase_lively` with the
  lively style (seeded noise);
- `spin`: standing, then a left spin, then walking;
- `shared`: two characters sharing one ball, the defender pressing steal;
- `live`: a Blender LiveSession on an imported CMU armature (keyboard W then D, recording on),
  through the bpy module, as the Live panel runs it.
Per frame: local rotations, root translation, world joint positions and the ball.
Tolerances: 1e-6 m for positions, 1e-6 for quaternion components (sign-aligned).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
CMU = REPO.parent / "shared" / "data" / "cmu"
DT = 1.0 / 30.0


def _controller_class():
    from addon.core.runtime.controller import Controller
    return Controller


def _default_bundle():
    from addon.core.bundle import load_bundle
    from addon.core.presets import shipped_folder
    return load_bundle(shipped_folder("models") / "default.npz")


def _run(controller, controls_per_frame):
    """Step `controller` through the frames; per character arrays of rotations, roots, positions, ball."""
    frames = {k: [] for k in ("rotations", "roots", "positions", "ball")}
    for controls in controls_per_frame:
        results = controller.step(DT, controls)
        frames["rotations"].append([r.rotations for r in results])
        frames["roots"].append([r.root_translation for r in results])
        frames["positions"].append([r.positions for r in results])
        frames["ball"].append([r.ball for r in results])
    return {k: np.asarray(v, dtype=np.float64) for k, v in frames.items()}


def record_core() -> dict:
    from addon.core.control_curves import load_control_preset
    from addon.core.styles import get_style
    from addon.core.synthesis import synthesize
    bundle = _default_bundle()
    out = {}
    for key, style in (("showcase", None), ("showcase_lively", get_style("lively"))):
        s = synthesize(bundle, load_control_preset("showcase"), 14.0, style=style)
        out[f"{key}/rotations"] = s.take.rotations
        out[f"{key}/roots"] = s.take.translations[:, 0]
        out[f"{key}/positions"] = s.positions
        out[f"{key}/ball"] = s.take.ball

    Controller = _controller_class()
    spin = Controller(bundle, characters=1)
    plan = [{}] * 30 + [{"spin": 1.0}] + [{}] * 45 + [{"move_x": 1.0}] * 45
    for name, values in _run(spin, plan).items():
        out[f"spin/{name}"] = values

    shared = Controller(bundle, characters=2, positions=[[0.0, 0.0], [0.0, -0.8]], shared_ball=True)
    plan = [[{"move_x": 0.3}, {}]] * 10 + [[{"move_x": 0.3}, {"steal": 1.0}]] * 50
    for name, values in _run(shared, plan).items():
        out[f"shared/{name}"] = values
    return out


def record_live() -> dict:
    """One LiveSession recording in the bpy module (imported here so that core runs without it)."""
    import bpy
    import addon
    from addon.blender.jobs import live as live_session
    from addon.blender.jobs.live import LiveSession
    if not hasattr(bpy.types.Scene, "courtside"):
        addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy2(CMU / "06_02.bvh", Path(tmp) / "06_02.bvh")
        assert bpy.ops.courtside.import_clips(files=[{"name": "06_02.bvh"}], directory=f"{tmp}/") == {'FINISHED'}
    armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    session = LiveSession(_default_bundle(), [armature], scene=bpy.context.scene).start()
    session.recording = True
    session.pressed.add("W")
    for _ in range(45):
        session.tick(live_session.STEP_S)
    session.pressed.add("D")
    for _ in range(45):
        session.tick(live_session.STEP_S)
    rec = session.recordings[0]
    out = {}
    for name in ("rotations", "roots", "balls", "contacts", "phases"):
        out[f"live/{name}"] = np.asarray(getattr(rec, name), dtype=np.float64)
    session.stop()
    return out


def compare(a_path, b_path, tol=1e-6) -> int:
    a, b = np.load(a_path), np.load(b_path)
    worst = 0.0
    bad = []
    for key in sorted(set(a.files) | set(b.files)):
        if key not in a.files or key not in b.files:
            bad.append(f"{key}: only in {'the first' if key in a.files else 'the second'}")
            continue
        x, y = a[key], b[key]
        if x.shape != y.shape:
            bad.append(f"{key}: shapes {x.shape} and {y.shape}")
            continue
        if "rotations" in key:  # q and -q are one rotation
            sign = np.where((x * y).sum(-1, keepdims=True) < 0, -1.0, 1.0)
            y = y * sign
        err = float(np.abs(x - y).max()) if x.size else 0.0
        worst = max(worst, err)
        print(f"{key:28s} {str(x.shape):18s} max |diff| {err:.3g}")
        if not err <= tol:
            bad.append(f"{key}: {err:.3g} > {tol:g}")
    print(f"worst difference {worst:.3g} (tolerance {tol:g})")
    for line in bad:
        print("DIFFERENT:", line)
    return 1 if bad else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("out")
    rec.add_argument("--no-live", action="store_true", help="skip the Blender LiveSession recording")
    cmp_ = sub.add_parser("compare")
    cmp_.add_argument("a")
    cmp_.add_argument("b")
    cmp_.add_argument("--tol", type=float, default=1e-6)
    args = parser.parse_args(argv)
    if args.command == "compare":
        return compare(args.a, args.b, args.tol)
    data = record_core()
    if not args.no_live:
        data.update(record_live())
    np.savez(args.out, **data)
    print(f"recorded {len(data)} arrays to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
