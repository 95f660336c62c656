"""Takes to USD: one UsdSkel Skeleton, one SkelAnimation per take behind a variant set.

Layer 2: talks to `pxr` and `core`, never to bpy. `pxr` is imported inside the functions, so this
module imports anywhere; inside Blender the same code runs on Blender's own `pxr`, in the tests and
the command line on usd-core (never both in one process).

Layout of a written file (see docs/export.md):

    /Character                 SkelRoot, defaultPrim, variant set "clip" (one variant per take)
        Skeleton               Skeleton: joints, bindTransforms, restTransforms, courtside:jointNames
        Animations             Scope
            <take>             SkelAnimation (inside its variant), courtside:<signal> float curves
        Ball                   Xform with a translate op, visibility (inside each variant with a ball)
            Sphere             Sphere, radius 0.12 m
        Body                   Mesh bound to the Skeleton (only with `mesh`: usd_mesh.py)

Time code f is frame f of the take; timeCodesPerSecond = framesPerSecond = the takes' fps.
"""
from __future__ import annotations

import errno
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import quat
from ..core.contacts import CONTACT_BONES
from ..core.atomic import NO_SPACE, write_atomic_path
from ..core.errors import CourtsideError
from ..core.labels import LABELS
from ..core.skeleton import Skeleton
from ..core.skinning import SkinnedMesh
from ..core.take import Take
from .usd_mesh import check_mesh, write_skinned_mesh

USD_EXTENSIONS = (".usda", ".usdc", ".usd")
BALL_RADIUS = 0.12  # metres: a size 7 basketball
# Z up -> Y up: world (x, y, z) -> (x, z, -y), a -90 degree turn about X (w, x, y, z).
_Z_TO_Y = np.array([np.sqrt(0.5), -np.sqrt(0.5), 0.0, 0.0])


def _pxr():
    """Import pxr late, so `import addon.exporters` works where USD is absent (and says so)."""
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt
    except ImportError as exc:  # pragma: no cover - only without any pxr
        raise CourtsideError(f"USD export needs the pxr module (usd-core, or Blender's own): {exc}") from None
    return Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt


# ----------------------------------------------------------------------------------------- names

def _identifier(name: str) -> str:
    """A USD identifier keeping every letter and digit: '06_02@30hz' -> '_06_02_30hz'."""
    from pxr import Tf

    name = str(name)
    return Tf.MakeValidIdentifier("_" + name if name[:1].isdigit() else name) or "_"


def usd_names(names) -> list[str]:
    """Valid, unique USD identifiers for `names`, in order ('06_02@30hz' -> '_06_02_30hz'; a
    repeat gets '_2', '_3', ...).

    The variant names of the takes, so callers can find a take's variant:
    `usd_names([t.name for t in takes])[k]`."""
    out, seen = [], set()
    for name in names:
        base = _identifier(name)
        token, n = base, 2
        while token in seen:
            token, n = f"{base}_{n}", n + 1
        seen.add(token)
        out.append(token)
    return out


def joint_paths(skeleton) -> list[str]:
    """UsdSkel joint tokens: each joint's path from its root ('Hips', 'Hips/Spine', ...)."""
    paths: list[str] = []
    siblings: dict[int, set[str]] = {}
    for name, parent in zip(skeleton.names, skeleton.parents):
        parent = int(parent)
        base = _identifier(name)
        taken = siblings.setdefault(parent, set())
        token, n = base, 2
        while token in taken:
            token, n = f"{base}_{n}", n + 1
        taken.add(token)
        paths.append(token if parent < 0 else f"{paths[parent]}/{token}")
    return paths


# ----------------------------------------------------------------------------------- the writer

def write_usd(path, takes, *, up_axis: str = "Z", overwrite: bool = False, root_name: str = "Character",
              variant_set: str = "clip", mesh: SkinnedMesh | None = None) -> Path:
    """Write `takes` (one skeleton) to a .usda / .usdc / .usd file, atomically; returns the path.
    `mesh` (weighted to the takes' skeleton, in its rest frame: the mannequin or a user's mesh) is
    bound to the Skeleton as /<root>/Body.

    Every problem (no takes, an empty take, two skeletons, two frame rates, an existing file, an
    unwritable folder) is a CourtsideError naming the file; a failure leaves no file behind.
    """
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    takes = list(takes)
    up_axis = str(up_axis).upper()
    _check_request(path, takes, up_axis, overwrite)
    if mesh is not None:
        check_mesh(mesh, len(takes[0].skeleton), path)
    root_token = Tf.MakeValidIdentifier(root_name)
    if root_token != root_name or variant_set != Tf.MakeValidIdentifier(variant_set):
        raise CourtsideError(f"root name '{root_name}' and variant set '{variant_set}' must be USD identifiers", path)

    skeleton = takes[0].skeleton
    fps = float(takes[0].fps)
    frames = max(t.frames for t in takes)
    y_up = up_axis == "Y"

    stage = Usd.Stage.CreateInMemory()
    stage.SetMetadata("comment", "Courtside export: UsdSkel takes, one variant per take (docs/export.md)")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if y_up else UsdGeom.Tokens.z)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames - 1)

    root = UsdSkel.Root.Define(stage, f"/{root_token}")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, root.GetPath().AppendChild("Skeleton"))
    joints = joint_paths(skeleton)
    skel.CreateJointsAttr(Vt.TokenArray(joints))
    skel.CreateJointNamesAttr(Vt.TokenArray([j.rsplit("/", 1)[-1] for j in joints]))  # what DCCs show
    names_attr = skel.GetPrim().CreateAttribute("courtside:jointNames", Sdf.ValueTypeNames.StringArray, custom=True)
    names_attr.Set(Vt.StringArray(list(skeleton.names)))
    names_attr.SetDocumentation("The joints' original names, in the order of `joints`")
    bind, rest = _rest_matrices(skeleton, y_up)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(bind))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(rest))
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    UsdGeom.Scope.Define(stage, root.GetPath().AppendChild("Animations"))
    if mesh is not None:
        write_skinned_mesh(stage, root.GetPath(), skel.GetPath(), mesh, joints, y_up)

    variants = usd_names([t.name for t in takes])
    vset = root.GetPrim().GetVariantSets().AddVariantSet(variant_set)
    for take, variant in zip(takes, variants):
        vset.AddVariant(variant)
        vset.SetVariantSelection(variant)
        with vset.GetVariantEditContext():
            anim = _write_animation(stage, root.GetPath().AppendPath(f"Animations/{variant}"), take, joints, y_up)
            binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
            if take.ball is not None:
                _write_ball(stage, root.GetPath().AppendChild("Ball"), take.ball, y_up)
    vset.SetVariantSelection(variants[0])
    _export_atomic(stage, path)
    return path


def _check_request(path: Path, takes: list, up_axis: str, overwrite: bool) -> None:
    if path.suffix.lower() not in USD_EXTENSIONS:
        raise CourtsideError(f"a USD file must end in {', '.join(USD_EXTENSIONS)}, not '{path.suffix}'", path)
    if up_axis not in ("Z", "Y"):
        raise CourtsideError(f"up axis must be 'Z' or 'Y', not {up_axis!r}", path)
    if not takes:
        raise CourtsideError("nothing to export: no takes given", path)
    for take in takes:
        try:
            take.validate()
        except CourtsideError as exc:
            raise CourtsideError(exc.problem, path) from None
    first = takes[0]
    for take in takes[1:]:
        same = (take.skeleton.names == first.skeleton.names
                and np.array_equal(take.skeleton.parents, first.skeleton.parents))
        if not same:
            raise CourtsideError(f"takes '{first.name}' and '{take.name}' have different skeletons "
                                 "(joint names or hierarchy); one USD file holds one skeleton", path)
        if abs(float(take.fps) - float(first.fps)) > 1e-9:
            raise CourtsideError(f"takes '{first.name}' ({first.fps:g} fps) and '{take.name}' ({take.fps:g} fps) "
                                 "have different frame rates; resample them to one rate first "
                                 "(core.retime.common_rate; Export USD's Frame Rate option does it)", path)
    if path.exists() and not overwrite:
        raise CourtsideError("the file exists; pass overwrite=True to replace it", path)


def _matrices(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(N, 4, 4) USD matrices from rotation matrices (column vectors) and translations: USD uses
    row vectors, so the rotation goes in transposed and the translation in the last row."""
    m = np.zeros(rot.shape[:-2] + (4, 4))
    m[..., :3, :3] = np.swapaxes(rot, -1, -2)
    m[..., 3, :3] = pos
    m[..., 3, 3] = 1.0
    return m + 0.0  # no negative zeros in the text files


def _turn(v: np.ndarray) -> np.ndarray:
    """Z up -> Y up on vectors (..., 3), exactly: (x, y, z) -> (x, z, -y)."""
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def _rest_matrices(skeleton, y_up: bool):
    """bindTransforms (world rest) and restTransforms (local rest); rest rotations are identity, so
    only the Y-up turn, carried by the roots, rotates anything."""
    joints = len(skeleton)
    is_root = (skeleton.parents < 0)[:, None, None]
    turn = _turn(np.eye(3)).T if y_up else np.eye(3)  # columns: the images of x, y, z
    world_pos = _turn(skeleton.rest_positions()) if y_up else skeleton.rest_positions()
    root_offsets = _turn(skeleton.offsets) if y_up else skeleton.offsets
    local_rot = np.where(is_root, turn, np.eye(3))
    local_pos = np.where(is_root[:, 0], root_offsets, skeleton.offsets)
    return _matrices(np.broadcast_to(turn, (joints, 3, 3)), world_pos), _matrices(local_rot, local_pos)


def _to_file_axes(take: Take, y_up: bool):
    """The take's local rotations and translations, with the roots turned into Y up when asked."""
    rot = np.array(take.rotations, dtype=np.float64)
    trans = np.array(take.translations, dtype=np.float64)
    if y_up:
        roots = np.flatnonzero(take.skeleton.parents < 0)
        rot[:, roots] = quat.multiply(_Z_TO_Y, rot[:, roots])
        trans[:, roots] = _turn(trans[:, roots])
    return rot, trans


def _write_animation(stage, anim_path, take: Take, joints: list[str], y_up: bool):
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    anim = UsdSkel.Animation.Define(stage, anim_path)
    anim.CreateJointsAttr(Vt.TokenArray(joints))
    rot, trans = _to_file_axes(take, y_up)
    xyzw = np.ascontiguousarray(rot[..., [1, 2, 3, 0]], dtype=np.float32)  # GfQuatf's memory order
    trans32 = np.ascontiguousarray(trans, dtype=np.float32) + np.float32(0.0)  # no "-0" in .usda
    rot_attr = anim.CreateRotationsAttr()
    trans_attr = anim.CreateTranslationsAttr()
    # Scales never change (Courtside rigs do not scale): one default value, not a sample per frame.
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * len(joints)))
    signals = take.signals()
    curves = {}
    for name in signals:
        attr = anim.GetPrim().CreateAttribute(f"courtside:{name}", Sdf.ValueTypeNames.Float, custom=True)
        curves[name] = attr
    for f in range(take.frames):
        rot_attr.Set(Vt.QuatfArray.FromNumpy(xyzw[f]), f)
        trans_attr.Set(Vt.Vec3fArray.FromNumpy(trans32[f]), f)
    for name, values in signals.items():
        attr = curves[name]
        for f, v in enumerate(values.tolist()):
            attr.Set(v, f)
    # One "courtside" dictionary; read it with GetCustomDataByKey("courtside:takeName") (a key path).
    anim.GetPrim().SetCustomDataByKey("courtside", {
        "takeName": take.name,
        "frames": take.frames,
        "fps": float(take.fps),
        "signals": Vt.StringArray(list(signals)),
        "labels": Vt.StringArray(list(LABELS) if take.labels is not None else []),
        "contactBones": Vt.StringArray(list(CONTACT_BONES) if take.contacts is not None
                                       or take.phases is not None else []),
    })
    return anim


def _write_ball(stage, ball_path, ball: np.ndarray, y_up: bool):
    """The ball as an animated Xform; frames with an unknown ball (NaN) are invisible and keep no
    translate sample (USD holds / interpolates from the known ones)."""
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    ball = np.array(ball, dtype=np.float64)
    if y_up:
        ball = _turn(ball)
    xform = UsdGeom.Xform.Define(stage, ball_path)
    translate = xform.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat)
    visibility = xform.CreateVisibilityAttr()
    known = np.isfinite(ball).all(axis=1)
    previous = None
    for f in range(len(ball)):
        if known[f]:
            translate.Set(Gf.Vec3f(*ball[f].tolist()), f)
        state = UsdGeom.Tokens.inherited if known[f] else UsdGeom.Tokens.invisible
        if state != previous:  # visibility is held between samples: author the changes only
            visibility.Set(state, f)
            previous = state
    sphere = UsdGeom.Sphere.Define(stage, ball_path.AppendChild("Sphere"))
    sphere.CreateRadiusAttr(BALL_RADIUS)
    sphere.CreateExtentAttr([Gf.Vec3f(-BALL_RADIUS), Gf.Vec3f(BALL_RADIUS)])
    return xform


def _export_atomic(stage, path: Path) -> None:
    """Export the root layer through a temporary file beside `path` (same extension, so the same
    format), renamed into place: a failure leaves the old file or none, never half a file.

    USD reports a failed write as a list of C++ diagnostics (thousands of lines on a full disk, one
    per buffer flush); the user gets one line: the file and the first reason."""
    Tf = _pxr()[2]

    def export(tmp: Path) -> None:
        trap = Tf.DiagnosticTrap() if hasattr(Tf, "DiagnosticTrap") else None  # USD 25.05+
        trapped, ok = [], False
        try:
            if trap is not None:
                with trap as caught:
                    try:
                        ok = stage.GetRootLayer().Export(str(tmp))
                    finally:  # diagnostics not raised as the exception: keep them from stderr
                        trapped = [e.commentary for e in caught.GetErrors()]
                        caught.Clear()
            else:
                ok = stage.GetRootLayer().Export(str(tmp))
        except Exception as exc:  # Tf.ErrorException: its args are the Tf.Error diagnostics
            raise CourtsideError(f"USD could not write the file ({usd_failure(exc, trapped)})", path) from None
        if not ok:
            raise CourtsideError(f"USD could not write the file ({usd_failure(None, trapped)})", path)

    write_atomic_path(path, export)


def usd_failure(exc, commentaries=()) -> str:
    """One short reason from a failed USD call: 'No space left on device' when any diagnostic says
    so, else the first diagnostic's own words (no C++ function names, file names or line numbers)."""
    texts = [str(getattr(a, "commentary", a)) for a in (exc.args if exc is not None else ())] + list(commentaries)
    texts = [t.strip() for t in texts if str(t).strip()]
    full = os.strerror(errno.ENOSPC).lower()
    if any(full in t.lower() or NO_SPACE.lower() in t.lower() for t in texts):
        return NO_SPACE
    if not texts:
        return "it reported no reason"
    first = texts[0].splitlines()[0]
    quoted = re.search(r" : '(.*)'$", first)  # "Error in 'Fn' at line N in file F : 'what went wrong'"
    first = quoted.group(1) if quoted else first
    more = f" and {len(texts) - 1} more" if len(texts) > 1 else ""
    return (first if len(first) <= 200 else first[:200] + "...") + more


# ------------------------------------------------------------------------------ the read paths

def _open(path):
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    if not path.is_file():
        raise CourtsideError("no such USD file", path)
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as exc:
        raise CourtsideError(f"USD cannot open the file ({exc})", path) from None
    if stage is None:
        raise CourtsideError("USD cannot open the file", path)
    return stage


def _skel_root(stage, path):
    from pxr import UsdSkel

    prim = stage.GetDefaultPrim()
    if not prim or not prim.IsA(UsdSkel.Root):
        raise CourtsideError("the file's default prim is not a SkelRoot (not a Courtside export?)", path)
    return prim


def read_usd_world_positions(path, variant: str | None = None, *, variant_set: str = "clip") -> dict[str, np.ndarray]:
    """World joint positions (F, J, 3) of each variant (or just `variant`), keyed by variant name.

    An independent read path: USD's own skeleton evaluation (UsdSkel.Cache and SkelQuery), not
    Courtside's forward kinematics. F is the number of time samples of the variant's animation.
    Positions come back in Courtside's Z-up axes even from a Y-up file, so they compare with
    `take.world()[1]`.
    """
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    stage = _open(path)
    prim = _skel_root(stage, path)
    vset = prim.GetVariantSets().GetVariantSet(variant_set)
    names = vset.GetVariantNames() if prim.GetVariantSets().HasVariantSet(variant_set) else []
    if variant is not None and variant not in names:
        raise CourtsideError(f"no variant '{variant}' in variant set '{variant_set}' (has: {', '.join(names)})", path)
    wanted = [variant] if variant is not None else (names or [None])
    out = {}
    for name in wanted:
        stage = _open(path)  # a fresh stage per variant: no cached evaluation carries over
        prim = _skel_root(stage, path)
        if name is not None:
            stage.SetEditTarget(stage.GetSessionLayer())  # select without touching the file's layer
            prim.GetVariantSets().GetVariantSet(variant_set).SetVariantSelection(name)
        y_up = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
        cache = UsdSkel.Cache()
        root = UsdSkel.Root(prim)
        try:
            cache.Populate(root, Usd.TraverseInstanceProxies())
        except TypeError:  # older USD (Blender 4.2's): no predicate argument
            cache.Populate(root)
        skeletons = [p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton)]
        if not skeletons:
            raise CourtsideError("the SkelRoot holds no Skeleton", path)
        skel = UsdSkel.Skeleton(skeletons[0])
        query = cache.GetSkelQuery(skel)
        anim = query.GetAnimQuery()
        if not anim:
            raise CourtsideError(f"variant '{name}' binds no animation to the skeleton", path)
        times = [Usd.TimeCode(t) for t in anim.GetJointTransformTimeSamples()] or [Usd.TimeCode.Default()]
        xf_cache = UsdGeom.XformCache()
        frames = []
        for time in times:
            xf_cache.SetTime(time)
            to_world = np.array(xf_cache.GetLocalToWorldTransform(skel.GetPrim()))
            skel_space = np.array(query.ComputeJointSkelTransforms(time))
            frames.append((skel_space @ to_world)[:, 3, :3])  # row vectors: skel space, then world
        pos = np.stack(frames)
        if y_up:  # (x, y, z)_Y-up -> (x, -z, y)_Z-up, the inverse of the export turn
            pos = np.stack([pos[..., 0], -pos[..., 2], pos[..., 1]], axis=-1)
        out[name if name is not None else prim.GetName()] = pos
    return out


def _from_file_axes(v: np.ndarray, y_up: bool) -> np.ndarray:
    """File axes -> Courtside's Z up on vectors (..., 3): the inverse of `_turn` for a Y-up file."""
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1) if y_up else v


def read_usd_take(path, variant: str | None = None, *, variant_set: str = "clip") -> Take:
    """A Courtside UsdSkel export (`write_usd`) read back as a Take: its joints (their original names,
    `courtside:jointNames`), rest offsets, local rotations and translations, the `courtside:*` signal
    curves (contacts, phases, labels) and the ball (NaN where it is invisible), in Courtside's Z-up axes
    even from a Y-up file. `variant`: the take, when the file holds several. The take's name is the one it
    was written with (`courtside:takeName`), else the variant's.

    The reverse of the writer, read through USD's attributes (not its skeleton evaluation, which
    `read_usd_world_positions` is: compare the two to check a file). Every problem is a CourtsideError
    naming the file: not a SkelRoot, no take of that name, several takes and none picked, no animation.
    """
    Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    stage = _open(path)
    prim = _skel_root(stage, path)
    sets = prim.GetVariantSets()
    chosen = None
    if sets.HasVariantSet(variant_set):
        names = list(sets.GetVariantSet(variant_set).GetVariantNames())
        if variant is None and len(names) > 1:
            raise CourtsideError(f"the file holds several takes; pick one by its variant ({', '.join(names)})", path)
        if variant is not None and variant not in names:
            raise CourtsideError(f"no take '{variant}' (has: {', '.join(names)})", path)
        chosen = variant or names[0]
        stage.SetEditTarget(stage.GetSessionLayer())  # select without touching the file's layer
        sets.GetVariantSet(variant_set).SetVariantSelection(chosen)
    elif variant is not None:
        raise CourtsideError(f"no variant set '{variant_set}' to pick '{variant}' from", path)
    y_up = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    skel_prim = next((p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton)), None)
    anim_prim = next((p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Animation)), None)
    if skel_prim is None or anim_prim is None:
        raise CourtsideError("the SkelRoot holds no Skeleton with an animation", path)
    skel, anim = UsdSkel.Skeleton(skel_prim), UsdSkel.Animation(anim_prim)
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    names_attr = skel_prim.GetAttribute("courtside:jointNames")
    names = list(names_attr.Get()) if names_attr and names_attr.HasValue() else [j.rsplit("/", 1)[-1] for j in joints]
    index = {j: k for k, j in enumerate(joints)}
    parents = np.array([index.get(j.rsplit("/", 1)[0], -1) if "/" in j else -1 for j in joints])
    anim_joints = [str(j) for j in anim.GetJointsAttr().Get()]
    if anim_joints != joints:
        raise CourtsideError("the animation's joints are not the skeleton's, in its order", path)
    rest = np.array(skel.GetRestTransformsAttr().Get(), dtype=np.float64)  # (J, 4, 4), row vectors
    offsets = rest[:, 3, :3].copy()
    roots = np.flatnonzero(parents < 0)
    offsets[roots] = _from_file_axes(offsets[roots], y_up)
    skeleton = Skeleton(names, parents, offsets)
    times = anim.GetRotationsAttr().GetTimeSamples()
    if not times:
        raise CourtsideError("the animation has no time samples", path)
    rot = np.array([np.array(anim.GetRotationsAttr().Get(t)) for t in times], dtype=np.float64)[..., [3, 0, 1, 2]]
    trans = np.array([np.array(anim.GetTranslationsAttr().Get(t)) for t in times], dtype=np.float64)
    if y_up:
        rot[:, roots] = quat.multiply(quat.conjugate(_Z_TO_Y), rot[:, roots])
        trans[:, roots] = _from_file_axes(trans[:, roots], y_up)
    fps = float(anim_prim.GetCustomDataByKey("courtside:fps") or stage.GetTimeCodesPerSecond())
    take_name = anim_prim.GetCustomDataByKey("courtside:takeName") or chosen or path.stem

    def curves(names_):
        attrs = [anim_prim.GetAttribute(f"courtside:{n}") for n in names_]
        if not all(a and a.HasValue() for a in attrs):
            return None
        return np.array([[a.Get(t) for a in attrs] for t in times], dtype=np.float64)

    contacts = curves([f"contact_{bone}" for bone in CONTACT_BONES])
    phases = curves([f"phase_{bone}_{part}" for bone in CONTACT_BONES for part in ("sin", "cos")])
    phases = None if phases is None else phases.reshape(len(times), len(CONTACT_BONES), 2)
    labels = curves([f"label_{label}" for label in LABELS])
    ball = None
    ball_prim = next((p for p in Usd.PrimRange(prim) if p.GetName() == "Ball" and p.IsA(UsdGeom.Xform)), None)
    if ball_prim is not None:
        cache = UsdGeom.XformCache()
        ball = []
        for t in times:
            cache.SetTime(t)
            seen = UsdGeom.Imageable(ball_prim).ComputeVisibility(t) != UsdGeom.Tokens.invisible
            ball.append(np.array(cache.GetLocalToWorldTransform(ball_prim))[3, :3] if seen else [np.nan] * 3)
        ball = _from_file_axes(np.array(ball, dtype=np.float64), y_up)
    return Take(name=str(take_name), skeleton=skeleton, rotations=quat.normalize(rot), translations=trans, fps=fps,
                ball=ball, contacts=contacts, phases=phases, labels=labels).validate()


@dataclass
class ValidationReport:
    """What USD's validation framework said about a file."""

    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    validators: list[str] = field(default_factory=list)  # the names of the validators that ran


def usd_validation_report(path, *, variant_set: str = "clip") -> ValidationReport:
    """Run every registered validator (core, UsdGeom, UsdSkel, UsdShade, ...) on the file, once
    per variant of `variant_set` (a stage shows one selection at a time); messages from a
    variant other than the file's own selection are prefixed with `[variant]`."""
    _open(path)
    try:
        from pxr import UsdValidation
        registry = UsdValidation.ValidationRegistry()
        context_type, error_type = UsdValidation.ValidationContext, UsdValidation.ValidationErrorType
    except ImportError:
        from pxr import Usd
        if not hasattr(Usd, "ValidationRegistry"):
            raise CourtsideError("this USD build has no validation framework (USD 24.11 or newer needed)",
                                 path) from None
        registry = Usd.ValidationRegistry()  # USD 24.11: the framework lived in Usd
        context_type, error_type = Usd.ValidationContext, Usd.ValidationErrorType
    validators = list(registry.GetOrLoadAllValidators())
    context = context_type(validators)
    report = ValidationReport(validators=sorted(v.GetMetadata().name for v in validators))
    stage = _open(path)
    prim = stage.GetDefaultPrim()
    has_set = bool(prim) and prim.GetVariantSets().HasVariantSet(variant_set)
    selected = prim.GetVariantSets().GetVariantSet(variant_set).GetVariantSelection() if has_set else None
    variants = prim.GetVariantSets().GetVariantSet(variant_set).GetVariantNames() if has_set else [None]
    seen = set()
    for variant in variants:
        stage = _open(path)
        if variant is not None and variant != selected:
            stage.SetEditTarget(stage.GetSessionLayer())
            stage.GetDefaultPrim().GetVariantSets().GetVariantSet(variant_set).SetVariantSelection(variant)
        prefix = f"[{variant}] " if variant not in (None, selected) else ""
        for error in context.Validate(stage):
            if error.HasNoError():
                continue
            sites = ", ".join(_site(s) for s in error.GetSites())
            message = f"{error.GetName()}: {error.GetMessage()}" + (f" ({sites})" if sites else "")
            if message in seen:  # the same problem outside the variants shows up in each of them
                continue
            seen.add(message)
            if error.GetType() == error_type.Error:
                report.errors.append(prefix + message)
            elif error.GetType() == error_type.Warn:
                report.warnings.append(prefix + message)
    return report


def _site(site) -> str:
    if site.IsPrim():
        return str(site.GetPrim().GetPath())
    if site.IsProperty():
        return str(site.GetProperty().GetPath())
    return "layer" if site.IsValidSpecInLayer() else "stage"


def validate_usd(path) -> list[str]:
    """The validation errors of a USD file (empty: valid); warnings are in usd_validation_report."""
    return usd_validation_report(path).errors


__all__ = ["write_usd", "read_usd_take", "read_usd_world_positions", "validate_usd", "usd_validation_report", "ValidationReport",
           "usd_names", "joint_paths", "USD_EXTENSIONS", "BALL_RADIUS"]
