"""Make docs/images/blender_scene_06_02.png: what the Blender scene holds after the sidebar's main steps.

    python docs/images/make_scene_render.py [--clip ../shared/data/cmu/06_02.bvh] [--out PNG]

Panels cannot be screenshotted headless, so this runs the add-on's own operators in the bpy module
(on a copy of the CMU clip in a temporary folder, so no sidecar lands in ../shared): Import Clips,
Analyse Clip, Bake Clip; then it renders four frames of the baked take with Workbench (the
mannequin skinned to the armature, the reconstructed ball, the court floor) through the add-on's preview
renderer, and shrinks the PNG to a palette image for the docs.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clip", type=Path, default=REPO.parent / "shared" / "data" / "cmu" / "06_02.bvh")
    parser.add_argument("--out", type=Path, default=HERE / "blender_scene_06_02.png")
    args = parser.parse_args()

    import bpy

    from courtside.blender_session import ensure_registered, quiet

    with quiet():
        ensure_registered()
        bpy.ops.wm.read_factory_settings(use_empty=True)
    from addon.blender.data import ball as ball_object, library as clip_library
    from addon.blender.jobs import preview
    from addon.core.labels import values_from_segments

    with tempfile.TemporaryDirectory(prefix="courtside_render_") as tmp:
        clip = Path(tmp) / args.clip.name
        shutil.copy(args.clip, clip)
        with quiet():
            assert bpy.ops.courtside.import_clips(files=[{"name": str(clip)}], directory="") == {'FINISHED'}
            armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
            bpy.context.view_layer.objects.active = armature
            armature.select_set(True)
            assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
            assert bpy.ops.courtside.bake_clip() == {'FINISHED'}
        scene = bpy.context.scene
        entry = scene.courtside.clips[scene.courtside.active_clip_index]
        track = armature.animation_data.nla_tracks.get("Courtside")
        strips = [(s.name, int(s.frame_start), int(s.frame_end)) for s in track.strips] if track else []
        segments = [(s.label, s.start, s.end) for s in entry.segments]
        frames = [int(entry.frames * k / 4) + entry.frames // 8 for k in range(4)]
        ball = ball_object.find_ball(entry)
        if ball is not None:
            ball.color = (0.95, 0.42, 0.08, 1.0)  # the contact sheet's basketball orange
        labels = values_from_segments(clip_library.segments_of(entry), entry.frames)
        raw = Path(tmp) / "scene.png"
        with quiet():
            preview.render_contact_sheet(scene, armature, raw, frames, fps=entry.fps, columns=4, cell=(300, 420),
                                         labels=labels)
        from PIL import Image

        image = Image.open(raw).convert("RGB").quantize(colors=96, method=Image.Quantize.MEDIANCUT)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        image.save(args.out, optimize=True)
    print(f"{args.out} ({args.out.stat().st_size / 1024:.0f} KiB): frames {frames} of {entry.name}")
    print(f"  Courtside NLA track strips: {strips}")
    print(f"  label segments: {segments}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
