"""Gamepads through hidapi (layer 2: talks to hidapi and to `core`, never to bpy).

    hid_descriptor  a real HID report-descriptor parser and report decoder
    pads            report parsers: DualShock 4, DualSense (Edge), Switch Pro Controller, and
                    any HID gamepad (Xbox over Bluetooth included) from its descriptor
    switch_pro      the Switch Pro Controller's USB handshake and subcommand bytes
    calibration     raw readings -> GamepadState: per-axis calibration, dead zones
    manager         GamepadManager: enumerate, open, non-blocking reads, pad -> character slot,
                    unplug -> neutral input and a status message

`GamepadState` and the control mapping live in `core.control_mapping` (pure Python), so the
controller can use them without hidapi. Nothing here imports `hid` until a GamepadManager is made
without a hid module of its own.
"""
from ..core.control_mapping import GamepadState
from .calibration import DeadZones, PadCalibrator, PadReading, axial_dead_zone, radial_dead_zone
from .hid_descriptor import DescriptorError, parse_report_descriptor
from .manager import GamepadManager
from .pads import (DescriptorGamepadParser, DualSenseParser, DualShock4Parser, SwitchProParser,
                   identify_parser)

__all__ = ["GamepadState", "GamepadManager", "DeadZones", "PadCalibrator", "PadReading", "radial_dead_zone",
           "axial_dead_zone", "parse_report_descriptor", "DescriptorError", "DualShock4Parser",
           "DualSenseParser", "SwitchProParser", "DescriptorGamepadParser", "identify_parser"]
