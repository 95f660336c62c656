"""Scene properties: the clip library (`scene.courtside.clips`), the active clip, the library's contact
thresholds (`scene.courtside.contact_settings`; see contacts_ui), the network
(`scene.courtside.network`, `scene.courtside.training`; see network_props)."""
from __future__ import annotations

import json

import bpy

from ..core.library import ClipSummary
from . import anim, ball_object, contacts_ui, labels_ui, network_props


class COURTSIDE_PG_label_segment(bpy.types.PropertyGroup):
    """One action-label segment: a label over clip frames start..end (inclusive; Blender frame = + 1)."""

    label: bpy.props.EnumProperty(name="Label", items=labels_ui.LABEL_ITEMS)
    start: bpy.props.IntProperty(name="Start", min=0)
    end: bpy.props.IntProperty(name="End", min=0)


class COURTSIDE_PG_clip(bpy.types.PropertyGroup):
    """One library entry: a mocap file, its armature and its Action, plus what core found in it."""

    # `name` (the entry's name) comes with PropertyGroup; it is the Action's name.
    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH')
    fps: bpy.props.FloatProperty(name="FPS", min=0.0)
    frames: bpy.props.IntProperty(name="Frames", min=0)
    duration: bpy.props.FloatProperty(name="Duration", unit='TIME_ABSOLUTE', min=0.0)
    ball_source: bpy.props.StringProperty(name="Ball Source", default="none")
    armature: bpy.props.PointerProperty(name="Armature", type=bpy.types.Object)
    action: bpy.props.PointerProperty(name="Action", type=bpy.types.Action)
    skeleton_signature: bpy.props.StringProperty(name="Skeleton Signature")
    joints: bpy.props.IntProperty(name="Joints", min=0)
    unit_scale: bpy.props.FloatProperty(name="Unit Scale", description="File units times this is metres",
                                        precision=6)
    unit_name: bpy.props.StringProperty(name="Unit", default="m")
    height_m: bpy.props.FloatProperty(name="Height", unit='LENGTH', min=0.0)
    tpose_frame: bpy.props.IntProperty(name="T-pose Frame", description="Removed calibration frame (-1: none)",
                                       default=-1, min=-1)
    roles_json: bpy.props.StringProperty(name="Roles", description="Bone roles as JSON (role -> joint name)",
                                         default="{}")
    mirror_pairs_json: bpy.props.StringProperty(name="Mirror Pairs", default="[]")
    # What the analysis found, or the user decided (see analysis_ops, labels_ui).
    segments: bpy.props.CollectionProperty(type=COURTSIDE_PG_label_segment)
    active_segment_index: bpy.props.IntProperty(name="Active Segment", default=0, min=0)
    labels_edited: bpy.props.BoolProperty(
        name="Labels Edited", description="The segments are the user's: re-analysis keeps them")
    contacts_json: bpy.props.StringProperty(
        name="Contacts", description="Contact intervals per contact bone as JSON (clip frames, inclusive)",
        default="{}")
    ball_object: bpy.props.PointerProperty(name="Ball Object", type=bpy.types.Object,
                                           description="The clip's ball, animated; edit it and re-analyse")
    analyzed: bpy.props.BoolProperty(name="Analysed")
    contact_overrides: bpy.props.CollectionProperty(type=contacts_ui.COURTSIDE_PG_contact_override)
    active_override_index: bpy.props.IntProperty(name="Active Override", default=0, min=0)
    contact_overrides_edited: bpy.props.BoolProperty(
        name="Contact Overrides Edited",
        description="The overrides are the user's edits in Blender: analysis uses them over the sidecar's")

    @property
    def roles(self) -> dict:
        try:
            roles = json.loads(self.roles_json)
        except json.JSONDecodeError:
            return {}
        return roles if isinstance(roles, dict) else {}

    def fill_from(self, clip, armature, action) -> None:
        """Copy what the library shows from a core Clip."""
        self.name = action.name
        self.filepath = clip.source
        self.fps = clip.fps
        self.frames = clip.frames
        self.duration = clip.duration
        self.ball_source = clip.ball_source
        self.armature = armature
        self.action = action
        self.skeleton_signature = clip.skeleton.signature()
        self.joints = len(clip.skeleton)
        self.unit_scale = clip.unit_scale
        self.unit_name = clip.unit_name
        self.height_m = clip.height()
        self.tpose_frame = -1 if clip.tpose_frame is None else clip.tpose_frame
        self.roles_json = json.dumps(clip.roles)
        self.mirror_pairs_json = json.dumps([list(p) for p in clip.mirror_pairs])

    def summary(self) -> ClipSummary:
        """The core summary of this entry (for the command line's table)."""
        return ClipSummary(path=self.filepath, frames=self.frames, fps=self.fps, joints=self.joints,
                           unit_scale=self.unit_scale, unit_name=self.unit_name,
                           tpose_frame=None if self.tpose_frame < 0 else self.tpose_frame,
                           height_m=self.height_m, roles=self.roles,
                           mirror_pairs=[tuple(p) for p in json.loads(self.mirror_pairs_json or "[]")],
                           ball_source=self.ball_source)


def show_active_clip(scene) -> None:
    """Put the active clip's Action on its armature and fit the scene's frame range and rate to it."""
    library = scene.courtside
    if not 0 <= library.active_clip_index < len(library.clips):
        return
    clip = library.clips[library.active_clip_index]
    if clip.armature is not None and clip.action is not None:
        anim.assign_action(clip.armature, clip.action)
    if clip.frames > 0:
        scene.frame_start = 1
        scene.frame_end = clip.frames
        if not 1 <= scene.frame_current <= clip.frames:
            scene.frame_current = 1
    if clip.fps > 0:
        # Blender's rate is an integer over a base: 29.97 = 30 / 1.001.
        scene.render.fps = max(1, round(clip.fps))
        scene.render.fps_base = scene.render.fps / clip.fps


def _active_clip_changed(self, context):
    scene = self.id_data
    show_active_clip(scene)
    # The timeline's label markers and the visible ball follow the active clip.
    labels_ui.refresh_markers(scene)
    ball_object.show_only_active_ball(scene)


class COURTSIDE_PG_scene(bpy.types.PropertyGroup):
    clips: bpy.props.CollectionProperty(type=COURTSIDE_PG_clip)
    active_clip_index: bpy.props.IntProperty(name="Active Clip", default=0, min=0,
                                             update=_active_clip_changed)
    contact_settings: bpy.props.PointerProperty(type=contacts_ui.COURTSIDE_PG_contact_settings,
                                                name="Contact Thresholds")
    contact_bone: bpy.props.EnumProperty(name="Contact Bone", items=contacts_ui.BONE_ITEMS,
                                         description="The bone the contact override buttons work on")
    network: bpy.props.PointerProperty(type=network_props.COURTSIDE_PG_network)
    training: bpy.props.PointerProperty(type=network_props.COURTSIDE_PG_training)


classes = (COURTSIDE_PG_label_segment, *contacts_ui.property_classes, COURTSIDE_PG_clip, *network_props.classes,
           COURTSIDE_PG_scene)


def register_properties():
    bpy.types.Scene.courtside = bpy.props.PointerProperty(type=COURTSIDE_PG_scene)
    network_props.register_properties()


def unregister_properties():
    network_props.unregister_properties()
    del bpy.types.Scene.courtside
