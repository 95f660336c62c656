"""Build the training dataset from a clip library: mocap + sidecars -> X, G, Y rows.

Per clip: load and analyse it (contacts, ball, labels, phases; `core.analysis`), then for the clip
and its mirror, and for each 30 Hz frame shift (the paper's exports), compute every feature column
with `core.motion_features` in the layout of `core.features.FeatureLayout`. Row t holds the inputs
at frame t and the outputs of frame t + 1. Clips are split into training and validation as a whole
(all variants of a clip on one side), so validation measures clips the network never saw.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from addon.core.analysis import ClipAnalysis, analyze_clip
from addon.core.errors import CourtsideError
from addon.core.features import (CONTROL_FIELDS, CONTROL_PER_KEY, FPS, FUTURE_KEYS, PAST_KEYS, PHASE_KEYS,
                                 PHASE_OUTPUT_PER_BONE, ROOT_FIELDS, FeatureLayout, field_slice)
from addon.core.library import find_mocap, load_clip
from addon.core.mirror import lateral_axis, mirror_clip, reflect_vectors
from addon.core.motion_features import (BALL_KEY_OFFSETS, KEY_OFFSETS, PHASE_KEY_OFFSETS, PIVOT_SMOOTH_S, ball_features,
                                        ball_outputs, control_rows, dribble_pivot, key_frames, phase_updates,
                                        posture, root_frames, root_outputs)
from addon.core.runtime.encode import assemble, opponent_free
from addon.core.retime import picked_frames, resample
from addon.core.sidecar import file_digest, read_sidecar, sidecar_path
from addon.core.tpose import trim_held_pose

SEQUENCE_LENGTH = 8
BALL_CONTACT_BONES = ("left_hand", "right_hand", "ball")  # contacts (and phases) found from the ball


@dataclass
class DatasetSettings:
    paths: list[str] = field(default_factory=lambda: ["../shared/data/cmu"])
    fps: float = FPS
    shifts: int = 2  # frame-shift variants per clip (the paper exports twice)
    mirror: bool = True
    validation_fraction: float = 0.15
    validation_clips: list[str] = field(default_factory=list)  # names; overrides the fraction
    sidecar_folder: str | None = None
    require_labels: bool = False  # True: a clip without any label segment is an error
    # True: sequences with a frame inside a gap of the ball track (the ball unknown, known before and
    # after it in the clip: the solver lost it, it did not leave) are left out of training, since an
    # unknown ball is written as "no ball" (weight 0) and would teach the ball to vanish
    drop_ball_gaps: bool = False
    # True: the targets a ball-track gap leaves unknown (`ball_target_mask`: the ball, the hands' and
    # ball's contacts and phases, the dribble pivot) are left out of the loss, the rows kept
    mask_ball_gaps: bool = False


@dataclass
class ClipVariant:
    name: str
    clip_name: str
    X: np.ndarray
    G: np.ndarray
    Y: np.ndarray


def variant_features(analysis: ClipAnalysis, layout: FeatureLayout, fps: float, shift: int, mirrored: bool):
    """(X, G, Y) rows for one variant: frames 0 .. F-2 of the 30 Hz clip (each row predicts the next)."""
    if analysis.phases is None:  # too short for local phases: the gating network has no input for it
        return None
    clip = analysis.clip
    frames = picked_frames(clip, fps, shift)  # the analysis at the frames resample keeps
    contacts = analysis.contacts[frames].astype(float)
    vectors = analysis.phases.vectors[frames]  # (F, 5, 2)
    labels = analysis.label_values[frames]
    ball = None if analysis.ball is None else analysis.ball[frames]
    plane = np.array(analysis.points.floor_plane, dtype=float)
    if mirrored:
        axis = lateral_axis(clip.skeleton, clip.mirror_pairs)
        clip = mirror_clip(clip)
        swap = layout.mirrored_contacts  # left/right feet and hands swap, the ball stays
        contacts, vectors = contacts[:, swap], vectors[:, swap]
        ball = None if ball is None else reflect_vectors(ball, axis)
        plane[axis] = -plane[axis]
    clip = resample(clip, fps, shift)

    def floor_at(p):
        return plane[0] * p[..., 0] + plane[1] * p[..., 1] + plane[2]

    n = clip.frames
    if n < SEQUENCE_LENGTH + 1:
        return None
    names = clip.skeleton.names
    g_rot, g_pos = clip.world()
    root = root_frames(g_pos, names, clip.roles, floor_at, smooth_frames=3)
    velocity = np.gradient(root.position, axis=0)[:, :2] * fps
    ball_track = np.full((n, 3), np.nan) if ball is None else ball
    pivot, momentum = dribble_pivot(root, ball_track, floor_at, fps)
    now = np.arange(n)
    nxt = np.minimum(now + 1, n - 1)
    bones = [names.index(b) for b in layout.posture_bones]

    control = control_rows(root, velocity, pivot, momentum, labels, key_frames(n, KEY_OFFSETS), now)
    ball_in = ball_features(root, ball_track, fps, key_frames(n, BALL_KEY_OFFSETS), now)
    opp_w, opp, opp_d = opponent_free(n, len(bones))
    X = assemble(layout.inputs, n, control=control, posture=posture(g_rot, g_pos, bones, root, fps), ball=ball_in,
                 contacts=contacts[key_frames(n, BALL_KEY_OFFSETS)], opponent_weights=opp_w, opponent=opp,
                 opponent_distances=opp_d)
    G = assemble(layout.gating, n, phases=vectors[key_frames(n, KEY_OFFSETS)])

    # Outputs: frame t + 1 (the root's step relative to frame t, the rest in frame t + 1's root).
    future = control_rows(root, velocity, pivot, momentum, labels, key_frames(n, KEY_OFFSETS[PAST_KEYS + 1:] + 1), nxt)
    Y = assemble(layout.outputs, n, root=root_outputs(root, velocity, pivot, momentum, labels, now, nxt),
                 future_control=future, posture=posture(g_rot, g_pos, bones, root, fps, reference=nxt),
                 ball=ball_outputs(root, ball_track, fps, nxt), contacts=contacts[nxt],
                 phase_updates=phase_updates(vectors, key_frames(n, PHASE_KEY_OFFSETS)))
    rows = slice(0, n - 1)  # the last frame has no next frame
    assert X.shape[1] == layout.input_size and G.shape[1] == layout.gating_size and Y.shape[1] == layout.output_size
    return X[rows].astype(np.float32), G[rows].astype(np.float32), Y[rows].astype(np.float32)


def ball_gap_frames(analysis: ClipAnalysis, fps: float, shift: int) -> np.ndarray:
    """(F,) bool over the variant's frames: inside a gap of the ball track, unknown with the ball
    known earlier and later in the clip (the solver lost it). A clip without a ball, and a ball gone
    for good (after a shot, to the clip's end), have no gap."""
    frames = picked_frames(analysis.clip, fps, shift)
    if analysis.ball is None:
        return np.zeros(len(frames), dtype=bool)
    known = np.isfinite(analysis.ball[frames]).all(axis=-1)
    return ~known & np.maximum.accumulate(known) & np.maximum.accumulate(known[::-1])[::-1]


def ball_gap_rows(analysis: ClipAnalysis, fps: float, shift: int, rows: int) -> np.ndarray:
    """(rows,) bool: the variant's rows (frame t predicting t + 1) with frame t or t + 1 inside a gap
    of the ball track (`ball_gap_frames`)."""
    gap = np.r_[ball_gap_frames(analysis, fps, shift), False][:rows + 1]
    return gap[:rows] | gap[1:rows + 1]


def ball_target_mask(layout: FeatureLayout, gap: np.ndarray, rows: int) -> np.ndarray:
    """(rows, outputs) bool, False for the targets a gap of the ball track leaves unknown (`gap`: (F,)
    frames of the variant, `ball_gap_frames`): the next frame's ball, the hands' and the ball's
    contacts and phase updates, and the dribble pivot and momentum (smoothed over PIVOT_SMOOTH_S, so
    a gap reaches that far) of the root and of every future control key. An unknown ball is written
    as "no ball" (weight 0, no hand contact); without the mask those rows teach the ball to vanish
    from the hands (the shot clips' gathers); the posture and the root's travel are the mocap's and
    stay."""
    n = len(gap)
    known = np.ones((rows, layout.output_size), dtype=bool)
    if not gap.any():
        return known
    half = int(round(PIVOT_SMOOTH_S * FPS)) // 2 + 1
    near = np.convolve(gap.astype(float), np.ones(2 * half + 1), mode="same") > 0  # pivot's reach
    nxt = np.minimum(np.arange(rows) + 1, n - 1)
    ball_bones = [layout.contact_bones.index(b) for b in BALL_CONTACT_BONES if b in layout.contact_bones]

    ball = np.flatnonzero(gap[nxt])
    known[ball, layout.output("ball")] = False
    known[np.ix_(ball, layout.output("contacts").start + np.array(ball_bones))] = False
    root = known[:, layout.output("root")]  # (views: writing them writes `known`)
    for name in ("pivot", "momentum"):
        root[near[nxt], field_slice(ROOT_FIELDS, name)] = False
    future = known[:, layout.output("future_control")].reshape(rows, FUTURE_KEYS, CONTROL_PER_KEY)
    keys = key_frames(n, KEY_OFFSETS[PAST_KEYS + 1:] + 1)[:rows]
    for name in ("pivot", "momentum"):
        future[..., field_slice(CONTROL_FIELDS, name)] &= ~near[keys][..., None]
    known[:, layout.output("future_control")] = future.reshape(rows, -1)
    phases = known[:, layout.output("phase_updates")].reshape(rows, PHASE_KEYS, len(layout.contact_bones),
                                                               PHASE_OUTPUT_PER_BONE)
    keys = key_frames(n, PHASE_KEY_OFFSETS)[:rows]
    lost = gap[keys] | gap[np.minimum(keys + 1, n - 1)]  # (rows, keys): a phase step touching the gap
    phases[:, :, ball_bones] &= ~lost[..., None, None]
    known[:, layout.output("phase_updates")] = phases.reshape(rows, -1)
    return known


def skeleton_json(clip) -> dict:
    """The character's skeleton as the bundle carries it, so the runtime needs no mocap to pose it."""
    sk = clip.skeleton
    return {"names": list(sk.names), "parents": [int(p) for p in sk.parents],
            "offsets": np.round(sk.offsets, 6).tolist(),
            "tails": [None if np.isnan(t[0]) else np.round(t, 6).tolist() for t in sk.tails], "roles": clip.roles}


def _validation_names(names: list[str], settings: DatasetSettings) -> set[str]:
    if settings.validation_clips:
        unknown = set(settings.validation_clips) - set(names)
        if unknown:
            raise CourtsideError(f"validation clips not in the library: {', '.join(sorted(unknown))}")
        return set(settings.validation_clips)
    count = int(round(settings.validation_fraction * len(names)))
    if count == 0 or len(names) < 2:
        return set()
    picks = np.linspace(0, len(names) - 1, count + 2)[1:-1].round().astype(int)  # spread, not the ends
    return {sorted(names)[i] for i in picks}


def build_dataset(settings: DatasetSettings, progress=None):
    """Analyse every clip and build all rows. Returns (layout, arrays dict, meta dict)."""
    paths = find_mocap(settings.paths)
    if not paths:
        raise CourtsideError(f"no mocap files in {', '.join(map(str, settings.paths))}")
    started = time.perf_counter()
    analyses = []
    for i, path in enumerate(paths):
        sidecar = read_sidecar(sidecar_path(path, settings.sidecar_folder)) or {}
        # A pose held at an end (a capture exported past its take) would teach standing frozen mid-stride.
        clip = trim_held_pose(load_clip(path, sidecar_folder=settings.sidecar_folder, sidecar=sidecar))
        analysis = analyze_clip(clip, sidecar)
        if settings.require_labels and not analysis.segments:
            raise CourtsideError("clip has no action labels", path)
        analyses.append(analysis)
        if progress:
            progress(i + 1, len(paths), path.name)
    posture_bones = tuple(analyses[0].clip.roles["posture"])
    for a in analyses[1:]:
        if tuple(a.clip.roles["posture"]) != posture_bones:
            raise CourtsideError("clips have different posture bones; one dataset needs one skeleton", a.clip.source)
    layout = FeatureLayout(posture_bones)
    validation = _validation_names([a.clip.name for a in analyses], settings)
    X, G, Y, Y_known, sequences, is_val, variants = [], [], [], [], [], [], []
    base = 0
    for analysis in analyses:
        for mirrored in ([False, True] if settings.mirror else [False]):
            for shift in range(settings.shifts):
                rows = variant_features(analysis, layout, settings.fps, shift, mirrored)
                if rows is None:
                    continue
                x, g, y = rows
                X.append(x)
                G.append(g)
                Y.append(y)
                count = len(x)
                starts = np.arange(0, count - SEQUENCE_LENGTH + 1)
                if settings.drop_ball_gaps:
                    gap = np.r_[0, np.cumsum(ball_gap_rows(analysis, settings.fps, shift, count))]
                    starts = starts[gap[starts + SEQUENCE_LENGTH] == gap[starts]]  # no gap row inside
                if settings.mask_ball_gaps:
                    Y_known.append(ball_target_mask(layout, ball_gap_frames(analysis, settings.fps, shift), count))
                sequences.append(base + starts[:, None] + np.arange(SEQUENCE_LENGTH)[None])
                is_val.append(np.full(count, analysis.clip.name in validation))
                variants.append({"clip": analysis.clip.name, "mirrored": mirrored, "shift": shift,
                                 "rows": [base, base + count]})
                base += count
    if not X:
        raise CourtsideError("no clip is long enough to make training sequences")
    arrays = {"X": np.concatenate(X), "G": np.concatenate(G), "Y": np.concatenate(Y),
              "sequences": np.concatenate(sequences).astype(np.int64), "validation": np.concatenate(is_val)}
    if settings.mask_ball_gaps:
        arrays["y_known"] = np.concatenate(Y_known)
    first = analyses[0].clip
    meta = {"sources": _sources(settings), "settings": asdict(settings), "variants": variants,
            "skeleton": skeleton_json(first),
            "validation_clips": sorted(validation), "build_seconds": round(time.perf_counter() - started, 2)}
    return layout, arrays, meta


def build_and_save(settings: DatasetSettings, out_path, progress=None):
    from .data import save_dataset

    layout, arrays, meta = build_dataset(settings, progress)
    save_dataset(Path(out_path), arrays["X"], arrays["G"], arrays["Y"], arrays["sequences"], arrays["validation"],
                 layout, meta, y_known=arrays.get("y_known"))
    return layout, arrays, meta


def dataset_from_args(args, progress=print) -> str | None:
    """For the command lines: build RUN/dataset.npz from `--library`, or reuse it when its sources
    and settings are unchanged. Returns the dataset path to train on (None: use args.dataset)."""
    if not getattr(args, "library", None):
        return None
    from .data import load_dataset

    settings = DatasetSettings(paths=[str(p) for p in args.library], sidecar_folder=args.sidecar_dir,
                               validation_clips=list(args.validation_clips or []),
                               drop_ball_gaps=bool(getattr(args, "drop_ball_gaps", False)),
                               mask_ball_gaps=bool(getattr(args, "mask_ball_gaps", False)))
    out = Path(args.out) / "dataset.npz"
    if out.is_file():
        existing = load_dataset(out)
        if existing.meta.get("settings") == asdict(settings) and existing.meta.get("sources") == _sources(settings):
            progress(f"dataset: reusing {out} ({len(existing.X)} rows, hash {existing.hash[:12]})")
            return str(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    layout, arrays, meta = build_and_save(settings, out, lambda i, n, name: progress(f"dataset: {i}/{n} {name}"))
    masked = "" if "y_known" not in arrays else f", {int((~arrays['y_known']).any(axis=1).sum())} with ball targets masked"
    progress(f"dataset: {len(arrays['X'])} rows ({int(arrays['validation'].sum())} validation{masked}) "
             f"from {len(meta['sources'])} clips in {meta['build_seconds']} s -> {out}")
    return str(out)


def _sources(settings: DatasetSettings) -> list[dict]:
    """Mocap files and their sidecars (labels and contact edits change the data too)."""
    out = []
    for p in find_mocap(settings.paths):
        side = sidecar_path(p, settings.sidecar_folder)
        out.append({"file": p.name, "sha1": file_digest(p), "sidecar_sha1": file_digest(side) if side.is_file() else None})
    return out


__all__ = ["DatasetSettings", "build_dataset", "build_and_save", "variant_features", "ball_gap_frames", "ball_gap_rows",
           "ball_target_mask", "dataset_from_args"]
