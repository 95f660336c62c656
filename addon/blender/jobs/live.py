"""A live synthesis session: N armatures driven by one batched Controller, no modal or timer inside.

`LiveSession(bundle, [Character(armature, source, ...), ...]).start()` checks every armature
against the network's skeleton, takes their Actions off (kept for `stop()`), and builds one
`core.runtime.controller.Controller` for all characters. Each `tick(dt)`:

 1. input: per character, its control source becomes `Controls`: the keyboard (the set of held key
    names in `session.pressed`, fed by the modal operator, `core.control_mapping.map_keyboard`), a
    gamepad slot (`addon.devices.GamepadManager`, polled once per tick; no pad = neutral input and
    a status message), or a Control Rig (its F-curves evaluated at the session's frame);
 2. controller: one `Controller.step(dt, [controls...])` for every character;
 3. pose write: `core.bonespace.pose_basis` with each armature's rest, written with
    `pose.bones.foreach_set` (rotation_quaternion, location), and each character's ball sphere.
With `shared_ball` (the Live panel's "One Ball" checkbox, passed by the start operator) all characters
play with one ball (`Controller(..., shared_ball=True)`, the first character starts with it, the others
defend and steal it with the steal control): one sphere, "Courtside Live Ball", and the recording keeps
the ball in the first character's take only.
The milliseconds of each part are kept (`timings`, a running mean in `mean_ms`). With `recording`
on, every tick's result (pose, ball, predicted contacts, phases and actions) is kept per
character in a `core.take.TakeRecorder`; `jobs.bake.take_from_recording` turns it into a Take to bake.
`stop()` restores each armature's Action, pose, rotation modes and the scene frame. The character's
skeleton is the armature's rest (`data.armature.armature_skeleton`), checked against the network's own
(`network_skeleton`, with the bundle's parents passed explicitly).

An armature of another skeleton with a complete bone map (`Character.bone_map`, else the automatic map
from the bone names) is driven through the retarget's transfer (`core.retarget.PoseTransfer`): each
tick the controller's pose on the network's skeleton becomes the armature's (rest-relative world
rotations, chains of other counts, the path scaled by the leg ratio about where it started), and its
ball is scaled with it. The offline retarget's foot and hand IK is not run live.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import bpy
import numpy as np

from ...core import blas_threads
from ...core.bonespace import pose_basis, root_translations
from ...core.control_mapping import Controls, GamepadMapper, KeyboardMapper, normalise_keys
from ...core.runtime.controller import Controller
from ...core.errors import CourtsideError
from ...core.features import FRAME_S
from ...core.retarget import PoseTransfer
from ...core.retarget_map import BoneMap
from ...core.runtime.rig import skeleton_for_bundle
from ...core.skeleton import Skeleton, forward_kinematics
from ...core.take import TakeRecorder
from ..data import anim, control_rig
from ..data.ball import new_ball
from ..data.armature import armature_rest, armature_skeleton, bone_order, skeleton_difference

KEYBOARD, GAMEPAD, RIG = 'KEYBOARD', 'GAMEPAD', 'RIG'
SHARED_BALL = "Courtside Live Ball"  # the one ball sphere of a shared-ball session
SOURCES = (KEYBOARD, GAMEPAD, RIG)
STEP_S = FRAME_S  # one network frame a tick


@dataclass
class Character:
    """One live character: its armature, where its controls come from and its style preset."""

    armature: object
    source: str = KEYBOARD
    gamepad_slot: int = 0
    rig: object = None
    style: str | None = None
    bone_map: BoneMap | None = None  # for an armature of another skeleton (None: the automatic map)


@dataclass
class _Saved:
    action: object
    slot: object
    rotation_modes: list
    quaternions: np.ndarray
    locations: np.ndarray
    rotations_euler: np.ndarray
    scales: np.ndarray


def network_parents(bundle) -> list[int] | None:
    """The parents of the network's own skeleton, when its bundle carries them."""
    meta = bundle.metadata.get("skeleton") or {}
    if "parents" in meta and list(meta.get("names", ())) == list(bundle.skeleton_names):
        return list(meta["parents"])
    return None


def network_skeleton(obj, bundle) -> Skeleton:
    """The character's skeleton (Clip conventions, metres in the world) from an armature's rest, joints
    in the network's order; a CourtsideError naming what differs when it is not the network's."""
    names = list(bundle.skeleton_names)
    problem = skeleton_difference(obj, names, network_parents(bundle), "the network's")
    if problem:
        raise CourtsideError(f"armature '{obj.name}' does not match the network's skeleton: {problem}")
    return armature_skeleton(obj, names)


class LiveSession:
    """Live synthesis on armatures; see the module docstring. Not thread-safe: main thread only."""

    def __init__(self, bundle, characters, scene=None, user_styles=None, gamepads=None, settings=None,
                 shared_ball: bool = False):
        if not characters:
            raise CourtsideError("select at least one armature for a live session")
        self.bundle = bundle
        self.characters = [c if isinstance(c, Character) else Character(c) for c in characters]
        self.scene = scene or bpy.context.scene
        self.user_styles = user_styles
        self.settings = settings
        self.shared_ball = bool(shared_ball)
        self.pressed: set = set()
        self.recording = False
        self.recordings: list[TakeRecorder] = []
        self.timings = deque(maxlen=90)  # (input, controller, pose) ms per tick
        self.ticks = 0
        self.status = ""
        self.running = False
        self._gamepads = gamepads  # a GamepadManager (made when a character needs one)
        self.controller = None
        self.results = None

    # -- start / stop ------------------------------------------------------------------------------------
    def start(self) -> "LiveSession":
        names = tuple(self.bundle.skeleton_names)
        seen = set()
        for c in self.characters:
            obj = c.armature
            if obj is None or obj.type != 'ARMATURE':
                raise CourtsideError(f"'{getattr(obj, 'name', obj)}' is not an armature")
            if obj.name in seen:
                raise CourtsideError(f"armature '{obj.name}' is given twice")
            seen.add(obj.name)
            if c.source not in SOURCES:
                raise CourtsideError(f"unknown control source '{c.source}' (one of {', '.join(SOURCES)})")
            if c.source == RIG and not control_rig.is_control_rig(c.rig):
                raise CourtsideError(f"armature '{obj.name}' uses a Control Rig but none is set")
        skeletons = [self._own_skeleton(c) for c in self.characters]
        own = [sk for sk in skeletons if sk is not None]
        self.skeleton = own[0] if own else skeleton_for_bundle(self.bundle)
        # Armatures of other skeletons: the network's pose moved onto theirs (None: the network's own).
        self._transfers = [None if sk is not None else self._transfer(c) for c, sk in zip(self.characters, skeletons)]
        self._origins = [None] * len(self.characters)  # where each retargeted path is scaled about
        self._rest, self._pose_order = [], []
        for c, transfer in zip(self.characters, self._transfers):
            bone_names = names if transfer is None else transfer.target.names
            self._rest.append(armature_rest(c.armature, bone_names))
            pose_bones = c.armature.pose.bones
            self._pose_order.append(np.array([pose_bones.find(n) for n in bone_names]))
        positions = self._start_positions()
        styles = [c.style or None for c in self.characters]
        with blas_threads.runtime():  # its warm-up steps too
            self.controller = Controller(self.bundle, self.skeleton, characters=len(self.characters),
                                         style=styles, user_styles=self.user_styles, settings=self.settings,
                                         positions=positions, shared_ball=self.shared_ball)
        self._keyboards = [KeyboardMapper() for _ in self.characters]
        self._pads = [GamepadMapper() for _ in self.characters]
        self._rigs = [control_rig.RigSampler(c.rig) if c.source == RIG else None for c in self.characters]
        if any(c.source == GAMEPAD for c in self.characters) and self._gamepads is None:
            from ...devices.manager import GamepadManager  # noqa: PLC0415 - only when a pad is used
            slots = max(c.gamepad_slot for c in self.characters if c.source == GAMEPAD) + 1
            self._gamepads = GamepadManager(slots=max(slots, 1))
        self.start_frame = self.scene.frame_current
        self._fps = control_rig.scene_fps(self.scene)
        self._saved = [self._save(c.armature) for c in self.characters]
        for c in self.characters:
            anim_data = c.armature.animation_data
            if anim_data is not None:
                anim_data.action = None  # the live pose must not be overwritten by the Action
            for pose_bone in c.armature.pose.bones:
                pose_bone.rotation_mode = 'QUATERNION'
        if self.shared_ball:  # one ball, written from the first character's result (all are equal)
            self.balls = [self._ball_object(None)] + [None] * (len(self.characters) - 1)
        else:
            self.balls = [self._ball_object(c.armature) for c in self.characters]
        # One shared ball is baked once, with the first character's take (unknown in the others').
        self.recordings = [TakeRecorder(records_ball=not (self.shared_ball and i > 0))
                           for i in range(len(self.characters))]
        self.results = self.controller.results()
        self._write(self.results)
        self.running = True
        self.status = self._describe_sources()
        return self

    def _own_skeleton(self, character) -> Skeleton | None:
        """The armature's skeleton when it is the network's, else None (checked by `_transfer`)."""
        problem = skeleton_difference(character.armature, list(self.bundle.skeleton_names),
                                      network_parents(self.bundle), "the network's")
        return None if problem else network_skeleton(character.armature, self.bundle)

    def retargeted_map(self, i: int):
        """The bone map character `i` is driven through, or None when it has the network's skeleton
        (its recording is on the network's skeleton either way)."""
        transfer = self._transfers[i]
        return None if transfer is None else transfer.target_map

    def _transfer(self, character) -> PoseTransfer:
        """The pose transfer onto an armature of another skeleton; a CourtsideError naming the missing
        bones and the bone map's missing roles when it has neither the network's skeleton nor a map."""
        obj = character.armature
        bones = obj.data.bones
        try:  # every bone of the armature, parents first (as jobs.retarget's bake)
            target = armature_skeleton(obj, [bones[i].name for i in bone_order(bones)])
            return PoseTransfer(self.skeleton, target, character.bone_map)
        except CourtsideError as why:
            problem = skeleton_difference(obj, list(self.bundle.skeleton_names), network_parents(self.bundle),
                                          "the network's")
            raise CourtsideError(f"armature '{obj.name}' does not match the network's skeleton: {problem}; "
                                 f"and it cannot be retargeted: {why}") from None

    def _start_positions(self):
        """Each character starts under its armature's origin; coinciding ones 1.5 m apart."""
        out = []
        for c in self.characters:
            p = np.array(c.armature.matrix_world.translation, dtype=float)
            p[2] = 0.0
            while any(np.linalg.norm(p[:2] - q[:2]) < 0.5 for q in out):
                p[1] += 1.5
            out.append(p)
        return np.array(out)

    def _ball_object(self, armature):
        name = SHARED_BALL if armature is None else f"{armature.name} Live Ball"
        obj = bpy.data.objects.get(name)
        if obj is None:
            obj = new_ball(self.scene, name)
        if obj.animation_data is not None:
            obj.animation_data.action = None
        return obj

    @staticmethod
    def _save(obj) -> _Saved:
        anim_data = obj.animation_data
        bones = obj.pose.bones
        n = len(bones)
        arrays = {}
        for attr, width in (("rotation_quaternion", 4), ("location", 3), ("rotation_euler", 3), ("scale", 3)):
            flat = np.empty(n * width, dtype=np.float32)
            bones.foreach_get(attr, flat)
            arrays[attr] = flat
        return _Saved(action=anim_data.action if anim_data is not None else None,
                      slot=getattr(anim_data, "action_slot", None) if anim_data is not None else None,
                      rotation_modes=[b.rotation_mode for b in bones], quaternions=arrays["rotation_quaternion"],
                      locations=arrays["location"], rotations_euler=arrays["rotation_euler"],
                      scales=arrays["scale"])

    def stop(self) -> None:
        """Put every armature back as it was: Action (and slot), pose, rotation modes; the scene frame."""
        if not self.running:
            return
        self.running = False
        for c, saved in zip(self.characters, self._saved):
            obj = c.armature
            try:
                bones = obj.pose.bones
            except ReferenceError:  # the armature was deleted during the session
                continue
            for bone, mode in zip(bones, saved.rotation_modes):
                bone.rotation_mode = mode
            bones.foreach_set("rotation_quaternion", saved.quaternions)
            bones.foreach_set("location", saved.locations)
            bones.foreach_set("rotation_euler", saved.rotations_euler)
            bones.foreach_set("scale", saved.scales)
            if saved.action is not None:
                anim.assign_action(obj, saved.action)
                if saved.slot is not None and hasattr(obj.animation_data, "action_slot"):
                    obj.animation_data.action_slot = saved.slot
            obj.update_tag()
        self.scene.frame_set(self.start_frame)
        if self._gamepads is not None:
            self._gamepads.close()

    # -- the tick ---------------------------------------------------------------------------------------
    @property
    def frame(self) -> float:
        """The scene frame the session is at (Control Rigs are sampled here): 30 ticks a second."""
        return self.start_frame + self.ticks * STEP_S * self._fps

    def controls(self, dt: float) -> list[Controls]:
        """Every character's controls for this tick (polls the gamepads once)."""
        states = self._gamepads.poll() if self._gamepads is not None else None
        out, notes = [], []
        for i, c in enumerate(self.characters):
            if c.source == KEYBOARD:
                out.append(self._keyboards[i].step(self.pressed, dt))
            elif c.source == GAMEPAD:
                state = states[c.gamepad_slot] if states and c.gamepad_slot < len(states) else None
                if state is None or not state.connected:
                    from ...core.control_mapping import GamepadState  # noqa: PLC0415
                    state = GamepadState.neutral(connected=False)
                    why = self._gamepads.status if self._gamepads is not None else ""
                    notes.append(f"{c.armature.name}: no gamepad in slot {c.gamepad_slot + 1}, neutral input"
                                 + (f" ({why})" if why else ""))
                out.append(self._pads[i].step(state, dt))
            else:
                out.append(self._rigs[i].controls(self.frame, dt))
        self.status = "; ".join(notes) if notes else self._describe_sources()
        return out

    def tick(self, dt: float = STEP_S) -> list:
        """One step of every character: input -> controller -> pose. Returns the StepResults."""
        if not self.running:
            raise CourtsideError("the live session is not running")
        t0 = time.perf_counter()
        controls = self.controls(dt)
        t1 = time.perf_counter()
        with blas_threads.runtime():  # one BLAS thread: Blender's own threads keep cores busy (runtime.md)
            self.results = self.controller.step(dt, controls)
        t2 = time.perf_counter()
        self._write(self.results)
        t3 = time.perf_counter()
        self.ticks += 1
        if self.recording:
            for rec, r in zip(self.recordings, self.results):
                rec.append(r)
        self.timings.append(((t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3))
        return self.results

    def _basis(self, i, rotations, roots):
        rest = self._rest[i]
        translations = root_translations(self.skeleton, roots)
        transfer = self._transfers[i]
        if transfer is None:
            return pose_basis(self.skeleton.parents, rotations, translations, rest.rotations, rest.heads, rest.world)
        if self._origins[i] is None:  # the first pose: its floor point under the hips stays put
            self._origins[i] = transfer.origin(forward_kinematics(self.skeleton.parents, rotations, translations)[1])
        rotations, translations, _ = transfer.pose(rotations, translations, self._origins[i])
        return pose_basis(transfer.target.parents, rotations, translations, rest.rotations, rest.heads, rest.world)

    def _ball(self, i, ball):
        """Where character i's ball sphere goes: scaled with a retargeted body (a shared ball stays on
        the network's court, which all characters share)."""
        transfer = self._transfers[i]
        if transfer is None or self.shared_ball:
            return ball
        return transfer.scaled_ball(ball, self._origins[i])

    def _write(self, results) -> None:
        for i, (c, r) in enumerate(zip(self.characters, results)):
            rot, loc = self._basis(i, np.asarray(r.rotations)[None], np.asarray(r.root_translation)[None])
            bones = c.armature.pose.bones
            n = len(bones)
            order = self._pose_order[i]
            q = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (n, 1))
            t = np.zeros((n, 3), dtype=np.float32)
            q[order] = rot[0]
            t[order] = loc[0]
            if not (np.isfinite(q).all() and np.isfinite(t).all()):
                self.status = f"{c.armature.name}: the controller gave a non-finite pose; skipped"
                continue
            bones.foreach_set("rotation_quaternion", q.ravel())
            bones.foreach_set("location", t.ravel())
            c.armature.update_tag()
            ball = self.balls[i]
            if ball is not None and np.isfinite(r.ball).all():
                ball.location = [float(v) for v in self._ball(i, np.asarray(r.ball, dtype=float))]

    # -- reporting --------------------------------------------------------------------------------------
    def mean_ms(self) -> tuple[float, float, float]:
        """Mean (input, controller, pose write) milliseconds per tick over the last ticks."""
        if not self.timings:
            return (0.0, 0.0, 0.0)
        return tuple(float(v) for v in np.mean(np.array(self.timings), axis=0))

    def describe_timing(self) -> str:
        i, c, p = self.mean_ms()
        return f"{i + c + p:.1f} ms/step (input {i:.1f}, network {c:.1f}, pose {p:.1f})"

    def owner(self) -> int | None:
        """The character holding the shared ball (None: free; without a shared ball: None)."""
        if not self.shared_ball or self.controller is None:
            return None
        return self.controller.owner

    def _describe_sources(self) -> str:
        parts = []
        for c in self.characters:
            if c.source == GAMEPAD:
                parts.append(f"{c.armature.name}: gamepad {c.gamepad_slot + 1}")
            elif c.source == RIG:
                parts.append(f"{c.armature.name}: rig '{c.rig.name}'")
            else:
                parts.append(f"{c.armature.name}: keyboard")
        if self.shared_ball and self.controller is not None:
            owner = self.controller.owner
            parts.append("ball: free" if owner is None else f"ball: {self.characters[owner].armature.name}")
        return ", ".join(parts)

    def header_text(self) -> str:
        rec = f"  REC {len(self.recordings[0])}" if self.recording and self.recordings else ""
        return f"Courtside live: {self.describe_timing()}  |  {self.status}{rec}  |  ESC / right click: stop, Shift R: record"

    # -- keys from the modal operator --------------------------------------------------------------------
    def key_event(self, key: str, pressed: bool) -> None:
        name = next(iter(normalise_keys([key])))
        if pressed:
            self.pressed.add(name)
        else:
            self.pressed.discard(name)

    # -- recording -> Action -----------------------------------------------------------------------------
    def toggle_record(self) -> bool:
        self.recording = not self.recording
        return self.recording


__all__ = ["LiveSession", "Character", "network_skeleton",
           "KEYBOARD", "GAMEPAD", "RIG", "SOURCES", "STEP_S", "SHARED_BALL"]
