"""Scene properties: the clip library (`scene.courtside.clips`), the active clip, the library's contact
thresholds (`scene.courtside.contact_settings`, core's `ContactSettings`: every clip the library
analyses uses them, and its sidecar records them), the network (`scene.courtside.network`,
`scene.courtside.training`; see network_props)."""
from __future__ import annotations

import json
from dataclasses import fields

import bpy

from ...core.ball import BALL_RADIUS_M
from ...core.contacts import ContactSettings
from ...core.library import ClipSummary
from ..data import ball, library
from ..data.library import BONE_ITEMS, LABEL_ITEMS
from . import network_props

_CONTACT_DEFAULTS = ContactSettings()
FIXED_CONTACT_FIELDS = ("ball_radius",)  # the ball object is a 0.12 m sphere: not a threshold to tune


class COURTSIDE_PG_label_segment(bpy.types.PropertyGroup):
    """One action-label segment: a label over clip frames start..end (inclusive; Blender frame = + 1)."""

    label: bpy.props.EnumProperty(name="Label", items=LABEL_ITEMS)
    start: bpy.props.IntProperty(name="Start", min=0)
    end: bpy.props.IntProperty(name="End", min=0)


class COURTSIDE_PG_contact_override(bpy.types.PropertyGroup):
    """One contact override: the bone's contact forced on or off over clip frames start..end (inclusive)."""

    bone: bpy.props.EnumProperty(name="Bone", items=BONE_ITEMS)
    start: bpy.props.IntProperty(name="Start", min=0)
    end: bpy.props.IntProperty(name="End", min=0)
    value: bpy.props.BoolProperty(name="On", description="Forced in contact (on) or not (off)")


def _fixed_ball_radius(self) -> float:
    return BALL_RADIUS_M


class COURTSIDE_PG_contact_settings(bpy.types.PropertyGroup):
    """The library's contact thresholds: every field of core.contacts.ContactSettings, its defaults."""

    foot_height: bpy.props.FloatProperty(
        name="Foot Height", default=_CONTACT_DEFAULTS.foot_height, min=0.0, soft_max=0.5, step=0.5, precision=3,
        unit='LENGTH', description="A foot is in contact when its end is at most this high above the floor (m)")
    foot_speed: bpy.props.FloatProperty(
        name="Foot Speed", default=_CONTACT_DEFAULTS.foot_speed, min=0.0, soft_max=5.0, step=10, precision=2,
        unit='VELOCITY', description="... and slower than this (m/s)")
    hand_offset: bpy.props.FloatProperty(
        name="Hand Offset", default=_CONTACT_DEFAULTS.hand_offset, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="The palm centre, this far along the hand bone towards the fingers (m)")
    hand_margin: bpy.props.FloatProperty(
        name="Hand Margin", default=_CONTACT_DEFAULTS.hand_margin, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="A hand is in contact when the ball's surface is at most this far from "
                                   "the palm centre (m)")
    ball_radius: bpy.props.FloatProperty(
        name="Ball Radius", get=_fixed_ball_radius, precision=3, unit='LENGTH',
        description="The ball's radius (m), fixed: the ball object is a 0.12 m sphere")
    ball_margin: bpy.props.FloatProperty(
        name="Ball Margin", default=_CONTACT_DEFAULTS.ball_margin, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="The ball touches the floor when its surface is at most this high (m)")
    foot_gap_s: bpy.props.FloatProperty(
        name="Foot Gap", default=_CONTACT_DEFAULTS.foot_gap_s, min=0.0, soft_max=1.0, step=1, precision=3,
        unit='TIME_ABSOLUTE', description="A foot lifting for less than this stays in contact (marker noise, s)")
    foot_min_s: bpy.props.FloatProperty(
        name="Foot Min", default=_CONTACT_DEFAULTS.foot_min_s, min=0.0, soft_max=1.0, step=1, precision=3,
        unit='TIME_ABSOLUTE', description="A foot touch shorter than this is not a contact (s)")

    def to_core(self) -> ContactSettings:
        """The core settings; values rounded to 6 digits (Blender keeps 32-bit floats: 0.075 stays 0.075)."""
        return ContactSettings(**{f.name: float(f"{getattr(self, f.name):.6g}") for f in fields(ContactSettings)})

    def reset(self) -> None:
        for f in fields(ContactSettings):
            if f.name not in FIXED_CONTACT_FIELDS:
                setattr(self, f.name, getattr(_CONTACT_DEFAULTS, f.name))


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
    # What the analysis found, or the user decided (see jobs.analysis, ops.label_ops).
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
    contact_overrides: bpy.props.CollectionProperty(type=COURTSIDE_PG_contact_override)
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


def _active_clip_changed(self, context):
    scene = self.id_data
    library.show_active_clip(scene)
    # The timeline's label markers and the visible ball follow the active clip.
    library.refresh_markers(scene)
    ball.show_only_active_ball(scene)


class COURTSIDE_PG_scene(bpy.types.PropertyGroup):
    clips: bpy.props.CollectionProperty(type=COURTSIDE_PG_clip)
    active_clip_index: bpy.props.IntProperty(name="Active Clip", default=0, min=0,
                                             update=_active_clip_changed)
    contact_settings: bpy.props.PointerProperty(type=COURTSIDE_PG_contact_settings,
                                                name="Contact Thresholds")
    contact_bone: bpy.props.EnumProperty(name="Contact Bone", items=BONE_ITEMS,
                                         description="The bone the contact override buttons work on")
    network: bpy.props.PointerProperty(type=network_props.COURTSIDE_PG_network)
    training: bpy.props.PointerProperty(type=network_props.COURTSIDE_PG_training)


classes = (COURTSIDE_PG_label_segment, COURTSIDE_PG_contact_override, COURTSIDE_PG_contact_settings, COURTSIDE_PG_clip,
           *network_props.classes,
           COURTSIDE_PG_scene)


def register_properties():
    bpy.types.Scene.courtside = bpy.props.PointerProperty(type=COURTSIDE_PG_scene)
    network_props.register_properties()


def unregister_properties():
    network_props.unregister_properties()
    del bpy.types.Scene.courtside
