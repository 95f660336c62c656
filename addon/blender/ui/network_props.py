"""Properties of the network: the loaded one and the training settings (on the scene, saved with the
.blend), and the progress of a training run (on the window manager: not saved, not undone)."""
from __future__ import annotations

import bpy

from ...core.train_presets import PRESET_HELP, PRESETS


PRESET_ITEMS = [(name.upper(), name.title(), PRESET_HELP[name]) for name in PRESETS] + [
    ('CUSTOM', "Custom", "Only the settings below (the trainer's defaults for the rest)")]


def _apply_preset(self, context):
    """Choosing a preset fills the settings it names (the trainer also gets `--preset`, for the rest)."""
    values = PRESETS.get(self.preset.lower())
    if not values:
        return
    self.epochs, self.control_epochs = values["epochs"], values["control_epochs"]
    self.experts, self.hidden = values["experts"], values["hidden"][0]
    self.float16 = bool(values.get("float16", False))


class COURTSIDE_PG_network(bpy.types.PropertyGroup):
    """The loaded network: where its bundle is, and what it is (shown without reading the file)."""

    filepath: bpy.props.StringProperty(name="Bundle", subtype='FILE_PATH',
                                       description="The model bundle (.npz) the scene uses")
    is_default: bpy.props.BoolProperty(name="Default Network",
                                       description="The network that ships with Courtside (found again on "
                                                   "another machine)")
    # `name` (from PropertyGroup) is the bundle's file name.
    experts: bpy.props.IntProperty(name="Experts", min=0)
    hidden: bpy.props.StringProperty(name="Hidden Sizes", description="Motion network hidden layers, e.g. 512 x 512")
    inputs: bpy.props.IntProperty(name="Inputs", min=0)
    outputs: bpy.props.IntProperty(name="Outputs", min=0)
    gating_inputs: bpy.props.IntProperty(name="Gating Inputs", min=0)
    bones: bpy.props.IntProperty(name="Bones", min=0, description="Bones of the skeleton it was trained for")
    clips: bpy.props.StringProperty(name="Trained On", description="The clips it was trained on")
    dataset_hash: bpy.props.StringProperty(name="Dataset Hash")
    dataset_rows: bpy.props.IntProperty(name="Dataset Rows", min=0)
    size_mb: bpy.props.FloatProperty(name="Size", description="File size in MB", min=0.0, precision=2)
    dtype: bpy.props.StringProperty(name="Weights", default="float32")
    has_control_model: bpy.props.BoolProperty(name="Control Model")


class COURTSIDE_PG_training(bpy.types.PropertyGroup):
    """Settings of a training run (`courtside.train_network`); the trainer's own defaults otherwise."""

    preset: bpy.props.EnumProperty(
        name="Preset", default='FULL', update=_apply_preset,
        description="Settings to start from; the fields below can still be changed",
        items=PRESET_ITEMS)

    epochs: bpy.props.IntProperty(name="Epochs", default=70, min=0, soft_max=300,
                                  description="Motion network epochs (AdamWR cycles 10 + 20 + 40 = 70)")
    control_epochs: bpy.props.IntProperty(name="Control Epochs", default=10, min=0, soft_max=100,
                                          description="Epochs of the generative control model")
    experts: bpy.props.IntProperty(name="Experts", default=8, min=1, soft_max=16)
    hidden: bpy.props.IntProperty(name="Hidden Size", default=512, min=1, soft_max=2048,
                                  description="Units of each of the two hidden layers of the motion network")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    device: bpy.props.EnumProperty(name="Device", default='cpu', items=[
        ('cpu', "CPU", "Train on the processor"),
        ('cuda', "GPU (CUDA)", "Train on an NVIDIA GPU (needs a CUDA build of PyTorch)"),
    ])
    threads: bpy.props.IntProperty(name="Threads", default=0, min=0, soft_max=64,
                                   description="CPU threads of the trainer (0: PyTorch's choice)")
    balance_share: bpy.props.FloatProperty(
        name="Balance Rare Motion", default=0.0, min=0.0, max=0.5, step=1, precision=2,
        description="Draw rare motion (a held ball, shots, sharp turns) as if it made up about this share of "
                    "an epoch (0: every sequence once). 0.12 gives shots their knee dip, at some cost to "
                    "ball-keeping (docs/training.md)")
    float16: bpy.props.BoolProperty(name="Half-Size Bundle", description="Store the weights as float16")
    run_folder: bpy.props.StringProperty(
        name="Run Folder", subtype='DIR_PATH',
        description="Folder of the run (checkpoint, dataset, bundle); empty: one per scene and clip library "
                    "in the extension's user folder")


class COURTSIDE_PG_training_progress(bpy.types.PropertyGroup):
    """What the running (or last) training run reported; copied from TrainingSession.poll()."""

    state: bpy.props.EnumProperty(name="State", default='IDLE', items=[
        ('IDLE', "Idle", ""), ('RUNNING', "Running", ""), ('FINISHED', "Finished", ""),
        ('FAILED', "Failed", ""), ('CANCELLED', "Cancelled", "")])
    phase: bpy.props.StringProperty(name="Phase")
    status: bpy.props.StringProperty(name="Status")
    step: bpy.props.IntProperty(name="Step", min=0)
    total_steps: bpy.props.IntProperty(name="Steps", min=0)
    epoch: bpy.props.IntProperty(name="Epoch", min=0)
    epochs: bpy.props.IntProperty(name="Epochs", min=0)
    loss: bpy.props.FloatProperty(name="Loss", default=-1.0, precision=4, description="-1: not reported yet")
    val_loss: bpy.props.FloatProperty(name="Validation Loss", default=-1.0, precision=4,
                                      description="-1: not reported (no validation clips)")
    eta_s: bpy.props.FloatProperty(name="Time Left", default=-1.0, unit='TIME_ABSOLUTE',
                                   description="-1: not known yet")
    seconds: bpy.props.FloatProperty(name="Time", unit='TIME_ABSOLUTE', min=0.0)
    fraction: bpy.props.FloatProperty(name="Progress", min=0.0, max=1.0, subtype='FACTOR')
    error: bpy.props.StringProperty(name="Error")
    run_folder: bpy.props.StringProperty(name="Run Folder", subtype='DIR_PATH')


classes = (COURTSIDE_PG_network, COURTSIDE_PG_training, COURTSIDE_PG_training_progress)


def register_properties():
    bpy.types.WindowManager.courtside_training = bpy.props.PointerProperty(type=COURTSIDE_PG_training_progress)


def unregister_properties():
    del bpy.types.WindowManager.courtside_training
