"""Gamepads: the HID descriptor parser, the pad parsers, calibration, the manager and the mapping.

Descriptors and input reports are real bytes from real pads, kept in tests/data/hid with their
sources in each file's header: the hid-tools Sony descriptors, xpadneo's sysfs dumps and btmon
captures of Xbox pads, a usbhid-dump of a Switch Pro Controller, hidapi reads of DualShock 4
pads, and BlueRetro's Bluetooth HCI logs of a DualShock 4, a DualSense and a Switch Pro
Controller (their CRC-32s check the transcription). No pad is plugged in here, so the hidapi
device is a test double (`FakeHid`) that replays those bytes and raises OSError on read once
"unplugged", as hidapi does.
"""
import ast
import math
import random
import zlib
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from addon.core import control_mapping as cm
from addon.core.control_mapping import (TURN_RATE_MAX, Controls, GamepadMapper, GamepadState, KeyboardMapper,
                                        MappingConfig, map_gamepad, map_keyboard)
from addon.devices import hid_descriptor as hd
from addon.devices import switch_pro as sw
from addon.devices.calibration import (AxisCalibration, DeadZones, PadCalibrator, PadReading,
                                       TriggerCalibration, axial_dead_zone, radial_dead_zone)
from addon.devices.manager import GamepadManager, device_key
from addon.devices.pads import (BUTTONS_SONY, BUTTONS_XBOX_BT, BUTTONS_XINPUT, XBOX_BT_FALLBACK_DESCRIPTOR,
                                DescriptorGamepadParser, DualSenseParser, DualShock4Parser, SwitchProParser,
                                identify_parser, sony_crc_ok)

DATA = Path(__file__).parent / "data" / "hid"
REPO = Path(__file__).resolve().parents[1]


def descriptor(name: str) -> bytes:
    return hd.descriptor_from_hex((DATA / f"{name}.rdesc.hex").read_text())


def reports(name: str) -> dict:
    out = {}
    for line in (DATA / f"{name}_reports.txt").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        key, *hexes = line.split()
        out[key] = bytes.fromhex("".join(hexes))
    return out


DS4 = reports("ds4")
DS5 = reports("dualsense")
SWP = reports("switch_pro")
XBOX = reports("xbox")


def with_bytes(report: bytes, **changes) -> bytes:
    """A copy of a report with bytes changed: with_bytes(r, b5=0x28)."""
    b = bytearray(report)
    for k, v in changes.items():
        b[int(k[1:])] = v
    return bytes(b)


def resign(report: bytes) -> bytes:
    """Recompute a Sony Bluetooth report's CRC-32 after changing its bytes."""
    crc = zlib.crc32(report[:-4], zlib.crc32(b"\xa1"))
    return report[:-4] + crc.to_bytes(4, "little")


# --- the descriptor parser on real descriptors -------------------------------------------------

@pytest.mark.parametrize("name, length", [
    ("ds4_usb", 507), ("ds4_bt", 364), ("dualsense_usb", 257), ("dualsense_bt", 279),
    ("xbox_series_bt", 283), ("xbox_one_s_bt_windows", 307), ("xbox_elite2_bt", 1038),
    ("switch_pro_usb", 203)])
def test_real_descriptors_parse_to_their_end(name, length):
    raw = descriptor(name)
    assert len(raw) == length  # the byte count of the source (offsets / "N bytes" there)
    items = list(hd.iter_items(raw))
    assert items[-1].offset + 1 + items[-1].size == length
    d = hd.parse_report_descriptor(raw)
    assert d.uses_report_ids and d.fields


@pytest.mark.parametrize("name, kind, lengths", [
    ("ds4_usb", hd.INPUT, {1: 64}),
    ("ds4_usb", hd.OUTPUT, {5: 32}),
    ("ds4_bt", hd.INPUT, {1: 10, 0x11: 78, 0x12: 142, 0x19: 547}),
    ("ds4_bt", hd.FEATURE, {0x05: 41, 0x02: 37}),
    ("dualsense_usb", hd.INPUT, {1: 64}),
    ("dualsense_bt", hd.INPUT, {1: 10, 0x31: 78}),
    ("dualsense_bt", hd.FEATURE, {0x05: 41}),
    ("xbox_series_bt", hd.INPUT, {1: 17}),
    ("xbox_series_bt", hd.OUTPUT, {3: 9}),
    ("xbox_one_s_bt_windows", hd.INPUT, {1: 16, 2: 2, 4: 2}),
    ("xbox_elite2_bt", hd.INPUT, {1: 39, 2: 2, 4: 2, 5: 9, 10: 12}),
    ("switch_pro_usb", hd.INPUT, {0x30: 64, 0x21: 64, 0x81: 64}),
    ("switch_pro_usb", hd.OUTPUT, {0x01: 64, 0x10: 64, 0x80: 64, 0x82: 64})])
def test_report_lengths_from_descriptors(name, kind, lengths):
    d = hd.parse_report_descriptor(descriptor(name))
    for rid, n in lengths.items():
        assert d.report_length(kind, rid) == n, (name, kind, rid)
    # the captured reports have the lengths their descriptors declare
    assert len(DS4["usb01_clone1_a"]) == 64 and len(DS4["bt01_a"]) == 10 and len(DS4["bt11_a"]) == 78
    assert len(DS5["bt31_a"]) == 78 and len(XBOX["menu"]) == 17 and len(SWP["usb30_idle"]) == 64


def _roles(name, buttons=None):
    p = DescriptorGamepadParser(descriptor(name), buttons=buttons)
    return {role: hd.USAGE_NAMES.get(f.usage_at(i)) for role, (rid, f, i) in p.layout.axes.items()}, p


def test_gamepad_layouts_found_in_real_descriptors():
    roles, p = _roles("ds4_usb", BUTTONS_SONY)
    assert roles == {"lx": "X", "ly": "Y", "rx": "Z", "ry": "Rz", "lt": "Rx", "rt": "Ry"}
    assert p.layout.hat[1].logical_max == 7 and p.layout.hat[1].null_state and p.layout.reports == [1]
    roles, p = _roles("dualsense_usb", BUTTONS_SONY)
    assert roles == {"lx": "X", "ly": "Y", "rx": "Z", "ry": "Rz", "lt": "Rx", "rt": "Ry"}
    roles, p = _roles("ds4_bt", BUTTONS_SONY)
    assert roles["rx"] == "Z" and roles["lt"] == "Rx" and p.layout.reports == [1]  # 0x11 is vendor data
    # Xbox, current firmware: right stick on Z / Rz, triggers are Simulation Brake / Accelerator
    roles, p = _roles("xbox_series_bt")
    assert roles == {"lx": "X", "ly": "Y", "rx": "Z", "ry": "Rz", "lt": "Brake", "rt": "Accelerator"}
    assert p.layout.buttons == BUTTONS_XBOX_BT and p.layout.hat[1].logical_min == 1
    assert set(p.layout.usage_buttons.values()) == {"capture"}
    # Xbox One S, Windows-mode firmware: right stick on Rx / Ry (16-bit like X / Y), triggers on
    # the 10-bit Z / Rz, ten buttons, the guide button alone in report 2
    roles, p = _roles("xbox_one_s_bt_windows")
    assert roles == {"lx": "X", "ly": "Y", "rx": "Rx", "ry": "Ry", "lt": "Z", "rt": "Rz"}
    assert p.layout.buttons == BUTTONS_XINPUT and p.layout.reports == [1, 2]
    assert set(p.layout.usage_buttons.values()) == {"home"}
    roles, p = _roles("xbox_elite2_bt")
    assert roles["lt"] == "Brake" and p.layout.reports == [1, 2]  # not the keyboard report 5
    assert set(p.layout.usage_buttons.values()) == {"select", "home"}  # AC Back, AC Home


def test_switch_usb_descriptor_declares_a_report_0x30_the_pad_does_not_send():
    d = hd.parse_report_descriptor(descriptor("switch_pro_usb"))
    f30 = [f for f in d.fields_of(hd.INPUT, 0x30) if not f.constant]
    axes = [f for f in f30 if f.usage_at(0) == hd.GD_X]
    assert axes and axes[0].bit_size == 16 and axes[0].count == 4 and axes[0].logical_max == 65535
    assert [axes[0].usage_at(i) for i in range(4)] == [hd.GD_X, hd.GD_Y, hd.GD_Z, hd.GD_RZ]  # 4-byte usages
    hat = [f for f in f30 if f.usage_at(0) == hd.GD_HAT][0]
    assert not hat.null_state and (hat.logical_min, hat.logical_max) == (0, 7)
    # Read with this descriptor, the captured idle 0x30 report gives nonsense sticks; the
    # dedicated parser gives all four near the 12-bit centre.
    generic = DescriptorGamepadParser(descriptor("switch_pro_usb")).parse(SWP["usb30_idle"])
    dedicated = SwitchProParser().parse(SWP["usb30_idle"])
    assert all(abs(dedicated.axes[a] - 2048) < 120 for a in ("lx", "ly", "rx", "ry"))
    centre = 32767.5
    assert any(abs(generic.axes[a] - centre) > 0.5 * centre for a in ("lx", "ly", "rx", "ry"))


# --- the descriptor parser's rules, item by item -----------------------------------------------

GD_PAD = "05 01 09 05 a1 01"


def _d(text):
    return hd.parse_report_descriptor(bytes.fromhex(text))


def test_signed_fields_and_logical_maximum_rule():
    # X, Y: -127..127 in 8 bits (signed); Z: 15 00 25 FF is 0..255 (max read unsigned)
    d = _d(GD_PAD + " 15 81 25 7f 75 08 95 02 09 30 09 31 81 02 15 00 25 ff 95 01 09 32 81 02 c0")
    f_xy, f_z = d.fields
    assert f_xy.signed and (f_xy.logical_min, f_xy.logical_max) == (-127, 127)
    assert not f_z.signed and (f_z.logical_min, f_z.logical_max) == (0, 255)
    r = d.decode(bytes([0x81, 0x7F, 0xFF]))
    assert r.value(hd.GD_X)[0] == -127 and r.value(hd.GD_Y)[0] == 127 and r.value(hd.GD_Z)[0] == 255
    # 16-bit signed across the full range
    d = _d(GD_PAD + " 16 00 80 26 ff 7f 75 10 95 01 09 30 81 02 c0")
    assert d.decode(bytes([0x00, 0x80])).value(hd.GD_X)[0] == -32768
    assert d.decode(bytes([0xFF, 0x7F])).value(hd.GD_X)[0] == 32767


def test_bit_fields_across_byte_boundaries():
    # 4 padding bits, then two 12-bit values, then 3 buttons and 5 padding bits
    d = _d(GD_PAD + " 75 04 95 01 81 03 15 00 26 ff 0f 75 0c 95 02 09 30 09 31 81 02"
           " 05 09 19 01 29 03 25 01 75 01 95 03 81 02 75 01 95 01 81 03 c0")
    x, y = 0xABC, 0x123
    bits = (x << 4) | (y << 16) | (0b101 << 28)
    r = d.decode(bits.to_bytes(4, "little"))
    assert r.value(hd.GD_X)[0] == x and r.value(hd.GD_Y)[0] == y and r.buttons() == {1, 3}
    assert d.report_length(hd.INPUT, 0) == 4


def test_push_pop_usage_ranges_arrays_and_collections():
    # Push the Generic Desktop page and 8-bit size, switch to buttons, pop back for X.
    d = _d(GD_PAD + " 15 00 26 ff 00 75 08 a4 05 09 19 01 29 08 25 01 75 01 95 08 81 02 b4 95 01 09 30 81 02"
           # an array of buttons: two slots, values 1..16 select Button 1..16 (0 = none)
           " 05 09 19 01 29 10 15 01 25 10 75 08 95 02 81 00 c0")
    buttons, x, arr = d.fields
    assert buttons.usage_at(7) >> 16 == hd.PAGE_BUTTON and x.usage_at(0) == hd.GD_X and x.bit_size == 8
    assert not arr.variable and arr.usage_range == (hd.usage(9, 1), hd.usage(9, 16))
    assert x.application == hd.GD_GAMEPAD and x.collection == (hd.GD_GAMEPAD,)
    r = d.decode(bytes([0b10000001, 0x40, 5, 0]))
    assert r.buttons() == {1, 8, 5} and r.value(hd.GD_X)[0] == 0x40
    # usage list shorter than the count: the last usage repeats
    d = _d(GD_PAD + " 75 08 95 03 15 00 26 ff 00 09 30 09 31 81 02 c0")
    assert [d.fields[0].usage_at(i) for i in range(3)] == [hd.GD_X, hd.GD_Y, hd.GD_Y]


def test_multiple_report_ids_and_hat_null_states():
    d = _d(GD_PAD + " 85 01 15 00 26 ff 00 75 08 95 01 09 30 81 02"
           " 85 02 09 39 15 01 25 08 75 04 95 01 81 42 75 04 81 03 c0")
    assert d.report_ids() == [1, 2] and d.report_length(hd.INPUT, 2) == 2
    assert d.decode(bytes([1, 0x7F])).value(hd.GD_X)[0] == 0x7F
    hat = d.fields_of(hd.INPUT, 2)[0]
    assert [hd.hat_direction(v, hat) for v in (1, 3, 5, 7)] == [(0, 1), (1, 0), (0, -1), (-1, 0)]
    assert hd.hat_direction(2, hat) == (1, 1) and hd.hat_direction(0, hat) == (0, 0)  # null
    assert hd.hat_direction(15, hat) == (0, 0)
    assert d.decode(bytes([3, 0])) is None       # unknown report ID
    assert d.decode(bytes([2])) is None          # shorter than declared
    assert d.decode(b"") is None
    assert d.decode(bytes([2, 1, 0xEE])) is not None  # extra trailing bytes are allowed


@pytest.mark.parametrize("text, problem", [
    ("05", "truncated"), ("27 ff ff", "truncated"), ("fe 05 00 01", "truncated long"),
    ("b4", "pop"), ("c0", "end collection"), ("85 00", "report ID"), ("75 21", "32 bits"),
    ("19 05 29 01", "below minimum")])
def test_broken_descriptors_raise_descriptor_error(text, problem):
    with pytest.raises(hd.DescriptorError, match=problem):
        hd.parse_report_descriptor(bytes.fromhex(text))


def test_long_items_are_skipped():
    d = _d("fe 02 10 aa bb " + GD_PAD + " 75 08 95 01 15 00 26 ff 00 09 30 81 02 c0")
    assert d.decode(b"\x42").value(hd.GD_X)[0] == 0x42


# --- the dedicated parsers on real reports ---------------------------------------------------

def test_dualshock4_usb_reports():
    p = DualShock4Parser()
    for key in ("usb01_clone1_a", "usb01_clone1_b", "usb01_clone2_a"):
        r = p.parse(DS4[key])
        assert r.axes == {"lx": 128, "ly": 128, "rx": 128, "ry": 128, "lt": 0, "rt": 0}
        assert r.buttons == frozenset() and r.dpad == (0, 0)
    assert p.transport == "usb"
    # buttons in the same real report (hid-playstation bit layout): byte 5 = hat | square 0x10,
    # cross 0x20, circle 0x40, triangle 0x80; byte 6 = L1 R1 L2 R2 share options L3 R3; byte 7 = PS, pad
    r = p.parse(with_bytes(DS4["usb01_clone1_a"], b5=0x22, b6=0x61, b7=0x02, b8=200, b9=17))
    assert r.buttons == {"south", "dpad_right", "left_shoulder", "start", "left_stick", "touchpad"}
    assert r.dpad == (1, 0) and (r.axes["lt"], r.axes["rt"]) == (200, 17)
    assert p.parse(with_bytes(DS4["usb01_clone1_a"], b5=0x87)).dpad == (-1, 1)


def test_dualshock4_bluetooth_reports_and_crc():
    p = DualShock4Parser()
    assert p.parse(DS4["bt01_a"]).axes == {"lx": 0x85, "ly": 0x7A, "rx": 0x81, "ry": 0x80, "lt": 0, "rt": 0}
    assert p.transport == "bluetooth"
    for key, sticks in (("bt11_a", (0x84, 0x7B, 0x81, 0x80)), ("bt11_b", (0x85, 0x7A, 0x81, 0x80))):
        assert sony_crc_ok(DS4[key])
        r = p.parse(DS4[key])
        assert tuple(r.axes[a] for a in ("lx", "ly", "rx", "ry")) == sticks and not r.buttons
    # in the trace's later stretch byte 9 has bit 0 set in every report: the PS button held
    assert p.parse(DS4["bt11_c"]).buttons == {"home"}
    broken = with_bytes(DS4["bt11_a"], b3=0x00)
    assert p.parse(broken) is None                       # CRC no longer matches
    assert DualShock4Parser(check_crc=False).parse(broken).axes["lx"] == 0
    assert p.parse(resign(broken)).axes["lx"] == 0
    assert p.parse(DS4["bt11_a"][:77]) is None           # truncated
    assert p.parse(resign(with_bytes(DS4["bt11_a"], b1=0x40))) is None  # no HID data flag


def test_dualsense_bluetooth_and_usb_reports():
    p = DualSenseParser()
    a, b = p.parse(DS5["bt31_a"]), p.parse(DS5["bt31_b"])
    assert a.axes == {"lx": 0x7F, "ly": 0x80, "rx": 0x80, "ry": 0x80, "lt": 0, "rt": 0}
    assert b.axes["rx"] == 0x7F and not a.buttons and a.dpad == (0, 0)
    assert p.parse(with_bytes(DS5["bt31_a"], b20=0xFF)) is None  # CRC
    # buttons (struct dualsense_input_report: buttons[0] at common + 7) in the real report
    pressed = resign(with_bytes(DS5["bt31_a"], b9=0x84, b10=0x02, b11=0x05, b6=255))
    r = p.parse(pressed)
    assert r.buttons == {"north", "dpad_down", "right_shoulder", "home", "mute"} and r.axes["lt"] == 255
    # USB report 0x01 carries the same struct from byte 1 (the Bluetooth one from byte 2)
    usb = bytes([0x01]) + DS5["bt31_a"][2:65]
    assert len(usb) == 64 and p.parse(usb) == a and p.transport == "usb"
    assert DualSenseParser(edge=True).name == "DualSense Edge"


def test_switch_pro_full_and_simple_reports():
    p = SwitchProParser()
    # 12-bit sticks: x = b0 | (b1 & 0xF) << 8, y = b1 >> 4 | b2 << 4 (dekuNukem's formula)
    r = p.parse(SWP["usb30_idle"])
    assert (r.axes["lx"], r.axes["ly"], r.axes["rx"], r.axes["ry"]) == (0x831, 0x7C2, 0x7DC, 0x7B3)
    assert not r.buttons and p.mode == "full"
    reply = p.parse(SWP["bt21_ack_lights"])
    assert (reply.axes["lx"], reply.axes["ly"], reply.axes["rx"], reply.axes["ry"]) == (1978, 2036, 1964, 2101)
    # The same pad's simple reports, converted to that scale, sit within a few counts of it: the
    # 16-bit 0x3F values are x12 << 4 and 0xFFFF - (y12 << 4).
    simple = p.parse(SWP["bt3f_idle_a"])
    assert p.mode == "simple"
    for axis in ("lx", "ly", "rx", "ry"):
        assert abs(simple.axes[axis] - reply.axes[axis]) <= 4, axis
    # documented button example (bluetooth_hid_notes.md: "41 00 82") in the captured report:
    # right byte Y + R, left byte Up + ZL
    r = p.parse(with_bytes(SWP["usb30_idle"], b3=0x41, b4=0x00, b5=0x82))
    assert r.buttons == {"west", "right_shoulder", "dpad_up", "left_trigger"}
    assert r.axes["lt"] == 1.0 and r.axes["rt"] == 0.0 and r.dpad == (0, 1)
    r = p.parse(with_bytes(SWP["usb30_idle"], b4=0x1F))
    assert r.buttons == {"select", "start", "left_stick", "right_stick", "home"}


@pytest.mark.parametrize("key, buttons, dpad", [
    ("bt3f_b_y", {"south", "west"}, (0, 0)),
    ("bt3f_b_y_x_up", {"south", "west", "north", "dpad_up"}, (0, 1)),
    ("bt3f_bayx_upleft", {"south", "east", "west", "north", "dpad_up", "dpad_left"}, (-1, 1)),
    ("bt3f_y_left", {"west", "dpad_left"}, (-1, 0)),
    ("bt3f_home_capture", {"home", "capture"}, (0, 0)),
    ("bt3f_minus_plus", {"select", "start"}, (0, 0))])
def test_switch_pro_simple_report_buttons(key, buttons, dpad):
    r = SwitchProParser().parse(SWP[key])
    assert r.buttons == buttons and r.dpad == dpad


def test_xbox_bluetooth_reports_through_their_descriptor():
    p = DescriptorGamepadParser(descriptor("xbox_series_bt"))
    expected = {"menu": {"start"}, "view": {"select"}, "share": {"capture"}}
    for key, buttons in expected.items():
        r = p.parse(XBOX[key])
        assert r.buttons == buttons, key
        assert r.axes == {"lx": 0x7EEB, "ly": 0x805F, "rx": 0x7FEB, "ry": 0x8085, "lt": 0, "rt": 0}
        assert r.dpad == (0, 0)  # hat 0 is outside 1..8: released
    # the hat and triggers in the same real report: hat 3 = right, brake 1023, accelerator 512
    r = p.parse(with_bytes(XBOX["menu"], b13=3, b9=0xFF, b10=0x03, b11=0x00, b12=0x02))
    assert r.dpad == (1, 0) and r.axes["lt"] == 1023 and r.axes["rt"] == 512
    assert "dpad_right" in r.buttons
    # identify_parser picks the descriptor path for Microsoft pads, and the built-in descriptor
    # when the platform gives none
    assert isinstance(identify_parser(0x045E, 0x0B13, descriptor("xbox_series_bt")), DescriptorGamepadParser)
    fallback = identify_parser(0x045E, 0x0B13, None)
    assert XBOX_BT_FALLBACK_DESCRIPTOR == descriptor("xbox_series_bt")
    assert fallback.parse(XBOX["view"]).buttons == {"select"}


def test_xbox_windows_mode_guide_button_in_its_own_report():
    p = DescriptorGamepadParser(descriptor("xbox_one_s_bt_windows"))
    # report 1 (16 bytes): sticks centred, A held (XInput order, button 1)
    report1 = bytes([1, 0xEB, 0x7E, 0x5F, 0x80, 0xEB, 0x7F, 0x85, 0x80, 0, 0, 0, 0, 0, 0x01, 0])
    assert p.parse(report1).buttons == {"south"}
    assert p.parse(bytes([2, 1])).buttons == {"south", "home"}   # guide pressed: merged
    assert p.parse(bytes([2, 0])).buttons == {"south"}
    assert p.parse(bytes([4, 0x64])) is None                     # battery report: not pad state


def test_generic_parser_agrees_with_the_dedicated_ones():
    """Where a descriptor describes a report, reading it through the descriptor gives what the
    dedicated parser gives, for the real reports and for every button bit, hat value and a sweep
    of stick / trigger bytes set in them."""
    cases = [
        (DualShock4Parser(), descriptor("ds4_usb"), DS4["usb01_clone1_a"], 5),
        (DualShock4Parser(), descriptor("ds4_bt"), DS4["bt01_a"], 5),
        (DualSenseParser(), descriptor("dualsense_usb"), bytes([1]) + DS5["bt31_a"][2:65], 8),
        (DualSenseParser(), descriptor("dualsense_bt"), DS4["bt01_a"], 5),
    ]
    for dedicated, desc, base, button_byte in cases:
        generic = DescriptorGamepadParser(desc, buttons=BUTTONS_SONY)
        variants = [base]
        for bit in range(4, 8):
            variants.append(with_bytes(base, **{f"b{button_byte}": 8 | 1 << bit}))
        for hat in range(9):
            variants.append(with_bytes(base, **{f"b{button_byte}": hat}))
        for k in (1, 2):
            for bit in range(8):
                if k == 2 and bit > 2:
                    continue
                variants.append(with_bytes(base, **{f"b{button_byte}": 8, f"b{button_byte + k}": 1 << bit}))
        for v in (0, 1, 64, 127, 128, 200, 255):
            variants.append(bytes([base[0]]) + bytes([v] * (len(base) - 1)))
        for report in variants:
            a, b = dedicated.parse(report), generic.parse(report)
            assert a is not None and b is not None
            assert a.axes == b.axes and a.ranges == b.ranges, report.hex()
            assert a.buttons == b.buttons and a.dpad == b.dpad, report.hex()
    # Xbox: the Xbox profile and a default generic read of the same descriptor agree
    xbox = identify_parser(0x045E, 0x0B13, descriptor("xbox_series_bt"))
    plain = DescriptorGamepadParser(descriptor("xbox_series_bt"))
    for key in XBOX:
        assert xbox.parse(XBOX[key]) == plain.parse(XBOX[key])


def test_trigger_fallbacks_combined_z_and_slider_dial():
    # XInput pads seen through HID (Windows): X / Y, Rx / Ry sticks and both triggers on one Z axis
    xinput = bytes.fromhex(GD_PAD + " 15 00 27 ff ff 00 00 75 10 95 05 09 30 09 31 09 33 09 34 09 32 81 02"
                           " 05 09 19 01 29 0a 25 01 75 01 95 0a 81 02 75 06 95 01 81 03 c0")
    p = DescriptorGamepadParser(xinput)
    assert set(p.layout.axes) == {"lx", "ly", "rx", "ry", "lrt"}
    centre = 0x8000
    def report(z):
        return bytes(8) + z.to_bytes(2, "little") + b"\x01\x00"
    r = p.parse(report(0))        # all the way to the minimum: left trigger
    state = PadCalibrator().process(r)
    assert r.axes["lt"] == pytest.approx(32767.5) and r.axes["rt"] == 0.0 and state.left_trigger == 1.0
    assert PadCalibrator().process(p.parse(report(65535))).right_trigger == 1.0
    assert PadCalibrator().process(p.parse(report(centre))).left_trigger == 0.0
    assert r.buttons == {"south"}
    # no Z / Rz / Rx / Ry pairs at all, but a Slider and a Dial: those are the triggers
    sliders = bytes.fromhex(GD_PAD + " 15 00 26 ff 00 75 08 95 04 09 30 09 31 09 36 09 37 81 02 c0")
    p = DescriptorGamepadParser(sliders)
    assert set(p.layout.axes) == {"lx", "ly", "lt", "rt"}
    assert p.parse(bytes([128, 128, 255, 0])).axes["lt"] == 255


def test_identify_parser():
    assert isinstance(identify_parser(0x054C, 0x05C4), DualShock4Parser)
    assert isinstance(identify_parser(0x054C, 0x09CC), DualShock4Parser)
    assert isinstance(identify_parser(0x054C, 0x0BA0), DualShock4Parser)
    assert isinstance(identify_parser(0x054C, 0x0CE6), DualSenseParser)
    assert identify_parser(0x054C, 0x0DF2).edge
    assert isinstance(identify_parser(0x057E, 0x2009), SwitchProParser)
    assert identify_parser(0x1234, 0x5678, None) is None
    # a keyboard descriptor (boot keyboard) is not a gamepad
    keyboard = bytes.fromhex("05 01 09 06 a1 01 05 07 19 e0 29 e7 15 00 25 01 75 01 95 08 81 02 c0")
    assert identify_parser(0x1234, 0x5678, keyboard) is None
    # any other vendor's gamepad through its descriptor (here the DS4's, under another ID)
    other = identify_parser(0x2DC8, 0x6001, descriptor("ds4_usb"))
    assert isinstance(other, DescriptorGamepadParser) and other.parse(DS4["usb01_clone1_a"]) is not None


# --- calibration and dead zones -----------------------------------------------------------------

def test_radial_dead_zone_numbers():
    assert radial_dead_zone(0.05, 0.05, 0.1, 0.98) == (0.0, 0.0)
    x, y = radial_dead_zone(0.54, 0.0, 0.1, 0.98)
    assert x == pytest.approx(0.5) and y == 0.0
    x, y = radial_dead_zone(-0.3, 0.4, 0.1, 0.98)  # |v| = 0.5: direction kept, magnitude rescaled
    assert math.hypot(x, y) == pytest.approx(0.4 / 0.88)
    assert math.atan2(y, x) == pytest.approx(math.atan2(0.4, -0.3))
    assert math.hypot(*radial_dead_zone(0.6, 0.8)) == pytest.approx(1.0)
    # radial, not per axis: a small x with a large y keeps its x
    assert radial_dead_zone(0.05, 0.9)[0] > 0
    assert axial_dead_zone(0.02, 0.04, 0.98) == 0.0
    assert axial_dead_zone(0.51, 0.04, 0.98) == pytest.approx(0.5)
    assert axial_dead_zone(1.0, 0.04, 0.98) == 1.0
    with pytest.raises(ValueError):
        DeadZones(stick_inner=0.5, stick_outer=0.4)


def test_axis_calibration_numbers():
    cal = AxisCalibration(center=128, minus=255, plus=0)  # a HID Y axis: 0 = up = +1
    assert cal.normalize(0) == 1.0 and cal.normalize(255) == -1.0 and cal.normalize(128) == 0.0
    assert cal.normalize(191.5) == pytest.approx(-0.5) and cal.normalize(64) == pytest.approx(0.5)
    cal = AxisCalibration(center=2000, minus=500, plus=3500)
    assert cal.normalize(2750) == pytest.approx(0.5) and cal.normalize(4000) == 1.0
    cal.observe(3800)
    assert cal.plus == 3800 and cal.normalize(3800) == 1.0 and cal.normalize(2900) == pytest.approx(0.5)
    cal.observe(1000)  # inside the travel: no change
    assert cal.minus == 500
    trig = TriggerCalibration(rest=0, full=1023)
    assert trig.normalize(511.5) == pytest.approx(0.5) and trig.normalize(-5) == 0.0


def test_calibration_learns_the_idle_centre_at_connect():
    """The Switch Pro Controller's sticks rest about 1980 / 2034 on a 12-bit scale whose nominal
    centre is 2000; learned from the first idle reports, rest maps to exactly zero."""
    parser, cal = SwitchProParser(), PadCalibrator(dead_zones=DeadZones(stick_inner=0.0))
    idle = [SWP[k] for k in sorted(SWP) if k.startswith("bt3f_idle")]
    for r in idle:
        state = cal.process(parser.parse(r))
    assert cal.idle_learned
    lx, ly = cal.axes["lx"], cal.axes["ly"]
    assert lx.center == sorted(parser.parse(r).axes["lx"] for r in idle)[4] == 1979
    assert ly.center == 2034
    assert cal.process(parser.parse(SWP["bt3f_idle_a"])).left_stick == pytest.approx((0.0, 0.0), abs=2e-3)
    # without learning, the nominal centre would leave a visible offset at rest
    fresh = PadCalibrator(dead_zones=DeadZones(stick_inner=0.0), idle_samples=10 ** 6)
    off = fresh.process(parser.parse(SWP["bt3f_idle_a"])).left_stick
    assert abs(off[0]) > 0.01
    # observed extremes: after the real roll, full tilt in every direction reaches ~1
    for k in sorted(SWP):
        if k.startswith("bt3f_roll"):
            state = cal.process(parser.parse(SWP[k]))
    assert lx.minus < 500 or lx.plus > 3500 or ly.minus < 500 or ly.plus > 3500
    tilted = [cal.process(parser.parse(SWP[f"bt3f_roll_{i:02d}"])) for i in (15, 25, 29, 35)]
    assert all(math.hypot(*s.left_stick) > 0.95 for s in tilted)
    assert state.connected and math.hypot(*state.left_stick) < 0.1  # the roll ends at rest


def test_a_stick_held_at_connect_is_not_taken_for_rest():
    cal = PadCalibrator()
    held = PadReading(axes={"lx": 250, "ly": 128}, ranges={"lx": (0, 255), "ly": (255, 0)})
    for _ in range(20):
        s = cal.process(held)
    assert cal.axes["lx"].center == 127.5 and "lx" not in cal._learned
    assert s.left_stick[0] > 0.9


def test_calibrated_state_of_real_reports_is_neutral_at_rest():
    for parser, report in ((DualShock4Parser(), DS4["bt11_a"]), (DualSenseParser(), DS5["bt31_a"]),
                           (DescriptorGamepadParser(descriptor("xbox_series_bt")), XBOX["menu"]),
                           (SwitchProParser(), SWP["usb30_idle"])):
        state = PadCalibrator().process(parser.parse(report))
        assert state.left_stick == (0.0, 0.0) and state.right_stick == (0.0, 0.0)
        assert state.left_trigger == 0.0 and state.right_trigger == 0.0
    s = PadCalibrator().process(DescriptorGamepadParser(descriptor("xbox_series_bt")).parse(XBOX["menu"]))
    assert s.pressed("start") and not s.is_neutral


# --- the manager, with a hidapi test double -----------------------------------------------------

class FakePad:
    def __init__(self, info, descriptor=b"", responder=None):
        self.info, self.descriptor, self.responder = info, descriptor, responder
        self.queue, self.written, self.features = deque(), [], []
        self.present = True

    def push(self, *reports):
        self.queue.extend(reports)


class FakeHidDevice:
    """Test double of hidapi 0.15's hid.device (Cython API)."""

    def __init__(self, bus):
        self.bus, self.pad, self.nonblocking = bus, None, 0

    def open_path(self, path):
        pad = self.bus.pads.get(path)
        if pad is None or not pad.present:
            raise OSError("open failed")
        self.pad = pad

    def set_nonblocking(self, v):
        self.nonblocking = v
        return 0

    def read(self, max_length, timeout_ms=0):
        if self.pad is None:
            raise ValueError("not open")
        if not self.pad.present:
            raise OSError("read error")
        return list(self.pad.queue.popleft()[:max_length]) if self.pad.queue else []

    def write(self, buff):
        if not self.pad.present:
            raise OSError("write error")
        data = bytes(buff)
        self.pad.written.append(data)
        if self.pad.responder:
            self.pad.queue.extend(self.pad.responder(data))
        return len(data)

    def get_feature_report(self, report_num, max_length):
        self.pad.features.append((report_num, max_length))
        return [report_num] + [0] * (max_length - 1)

    def get_report_descriptor(self):
        return list(self.pad.descriptor)

    def close(self):
        self.pad = None


class FakeHid:
    def __init__(self):
        self.pads = {}

    def add(self, pad):
        self.pads[pad.info["path"]] = pad
        return pad

    def enumerate(self, vendor_id=0, product_id=0):
        return [dict(p.info) for p in self.pads.values() if p.present]

    def device(self):
        return FakeHidDevice(self)


def info(path, vid, pid, serial="", product="Wireless Controller"):
    return {"path": path, "vendor_id": vid, "product_id": pid, "serial_number": serial,
            "release_number": 0x100, "manufacturer_string": "", "product_string": product,
            "usage_page": 1, "usage": 5, "interface_number": 0}


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_manager_reads_assigns_and_survives_unplugging():
    bus, clock, messages = FakeHid(), Clock(), []
    ds4 = bus.add(FakePad(info(b"/dev/hidraw3", 0x054C, 0x05C4, "8c:41:f2:8d:e2:e0")))
    ds4.push(DS4["usb01_clone1_a"])
    m = GamepadManager(hid_module=bus, slots=2, on_status=messages.append, clock=clock)
    states = m.poll()
    assert states[0].connected and states[0].is_neutral and not states[1].connected
    assert ds4.features == [(0x05, 41)]
    assert "DualShock 4 (player 1) connected" in messages[-1]
    # a real report with cross held, then garbage: the last valid state stays
    ds4.push(with_bytes(DS4["usb01_clone1_a"], b5=0x28), b"\x01\x02", b"\x42" * 64, b"")
    assert m.poll()[0].pressed("south")
    ds4.push(b"\x99" * 10, b"\x11" * 78)
    assert m.poll()[0].pressed("south") and m.pads[device_key(ds4.info)].ignored == 4
    # unplugged mid-session: read raises OSError as hidapi does; neutral input and a message
    ds4.present = False
    states = m.poll()
    assert not states[0].connected and states[0].is_neutral
    assert "disconnected" in messages[-1] and "neutral input" in messages[-1]
    assert m.poll()[0] == GamepadState.neutral(connected=False)
    # another pad arrives: it gets the free slot 2, not the unplugged pad's slot 1
    ds5 = bus.add(FakePad(info(b"/dev/hidraw4", 0x054C, 0x0CE6, "aa:bb:cc:dd:ee:ff")))
    ds5.push(DS5["bt31_a"])
    clock.t += 2.0
    states = m.poll()
    assert states[1].connected and not states[0].connected
    # the first pad comes back on another path (Bluetooth this time): same serial, same slot
    ds4_bt = bus.add(FakePad(info(b"/dev/hidraw7", 0x054C, 0x05C4, "8c:41:f2:8d:e2:e0")))
    ds4_bt.push(DS4["bt11_a"])
    clock.t += 2.0
    states = m.poll()
    assert states[0].connected and "reconnected" in messages[-1] and "player 1" in messages[-1]
    # a third pad when both slots are taken: connected but unassigned
    xbox = bus.add(FakePad(info(b"/dev/hidraw9", 0x045E, 0x0B13, "44:16:22:00:11:22"),
                           descriptor=descriptor("xbox_series_bt")))
    xbox.push(XBOX["menu"])
    clock.t += 2.0
    m.poll()
    assert "all 2 slots are taken" in messages[-1]
    # give the Xbox pad slot 2: the DualSense becomes unassigned
    m.assign(device_key(xbox.info), 1)
    xbox.push(XBOX["menu"])
    assert m.poll()[1].pressed("start")
    assert m.pads[device_key(ds5.info)].slot is None
    # removed from the device list without a read error (e.g. macOS)
    xbox.present = False
    clock.t += 2.0
    assert not m.poll()[1].connected and "unplugged" in messages[-1]
    m.close()


def test_both_hidapi_flavours_are_driven_non_blocking():
    # hidapi 0.15 (this project's): hid.device() with open_path / set_nonblocking / read -> list
    bus = FakeHid()
    pad = bus.add(FakePad(info(b"/dev/hidraw3", 0x054C, 0x09CC, "a4:ae:12:00:00:01")))
    pad.push(with_bytes(DS4["usb01_clone1_a"], b5=0x18))
    m = GamepadManager(hid_module=bus)
    assert m.poll()[0].buttons == {"west"}
    assert m.pads[device_key(pad.info)].handle.dev.nonblocking == 1

    # the ctypes `hid` package: hid.Device(path=...), .nonblocking = True, read(size, timeout) -> bytes
    class CtypesDevice:
        def __init__(self, vid=None, pid=None, serial=None, path=None):
            self.pad = bus.pads[path]
            self.nonblocking = False

        def read(self, size, timeout=None):
            if not self.pad.present:
                raise OSError("read error")
            return self.pad.queue.popleft()[:size] if self.pad.queue else b""

        def write(self, data):
            self.pad.written.append(bytes(data))
            return len(data)

        def get_feature_report(self, report_id, size):
            return bytes([report_id]) + bytes(size - 1)

        def close(self):
            pass

    class CtypesHid:
        Device = CtypesDevice

        def enumerate(self, vid=0, pid=0):
            return bus.enumerate()
    pad.push(DS4["usb01_clone2_a"])
    m = GamepadManager(hid_module=CtypesHid())
    assert m.poll()[0].connected and m.pads[device_key(pad.info)].handle.dev.nonblocking is True
    pad.present = False
    assert not m.poll()[0].connected


def test_manager_never_raises():
    class Exploding:
        def enumerate(self):
            raise OSError("bus gone")

        def device(self):
            raise OSError("no")
    m = GamepadManager(hid_module=Exploding(), slots=1, on_status=lambda s: 1 / 0)
    assert m.poll() == [GamepadState.neutral(connected=False)]
    assert "Cannot list HID devices" in m.status
    # a device that fails to open (hidapi's own device class on a path that does not exist)
    hid = pytest.importorskip("hid")

    class RealDeviceFakeList:
        device = hid.device

        def enumerate(self):
            return [info(b"/dev/hidraw-that-does-not-exist", 0x054C, 0x05C4)]
    m = GamepadManager(hid_module=RealDeviceFakeList(), slots=1)
    assert m.poll() == [GamepadState.neutral(connected=False)]
    assert "Cannot open" in m.status
    # the real hidapi module with no pads plugged in
    assert GamepadManager(hid_module=hid).poll()[0] == GamepadState.neutral(connected=False)


def test_manager_without_hidapi(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "hid", None)  # import hid raises ImportError
    m = GamepadManager()
    assert "hidapi module is not installed" in m.status
    assert m.poll() == [GamepadState.neutral(connected=False)] * 4


def test_one_pad_listed_once_per_collection_is_opened_once():
    """hidapi lists the Elite 2 once per top-level collection (gamepad, keyboard) on one path."""
    pad_info = info(b"/dev/hidraw2", 0x045E, 0x0B05, "98:7a:14:00:00:01")
    keyboard_info = dict(pad_info, usage=6)

    class TwoCollections(FakeHid):
        def enumerate(self, vendor_id=0, product_id=0):
            return [dict(keyboard_info), dict(pad_info)]
    bus = TwoCollections()
    bus.add(FakePad(pad_info, descriptor=descriptor("xbox_elite2_bt")))
    m = GamepadManager(hid_module=bus)
    m.poll()
    assert len(m.pads) == 1 and next(iter(m.pads.values())).info["usage"] == 5
    # a Microsoft collection whose descriptor has no gamepad gets no built-in fallback
    keyboard = bytes.fromhex("05 01 09 06 a1 01 05 07 19 e0 29 e7 15 00 25 01 75 01 95 08 81 02 c0")
    assert identify_parser(0x045E, 0x0B05, keyboard) is None
    assert identify_parser(0x045E, 0x0B05, b"\x05") is not None  # unreadable: built-in descriptor


def test_manager_ignores_non_gamepads():
    bus = FakeHid()
    mouse = info(b"/dev/hidraw0", 0x046D, 0xC077, product="Mouse")
    mouse.update(usage=2)
    bus.add(FakePad(mouse))
    m = GamepadManager(hid_module=bus)
    m.poll()
    assert m.pads == {}


# --- the Switch Pro Controller handshake, as bytes ---------------------------------------------

def test_switch_subcommand_bytes():
    assert sw.usb_command(0x02) == b"\x80\x02"
    assert sw.USB_INIT_SEQUENCE == (b"\x80\x02", b"\x80\x03", b"\x80\x02", b"\x80\x04")
    assert sw.set_input_report_mode(0) == bytes.fromhex("01 00 00 01 40 40 00 01 40 40 03 30")
    assert sw.set_input_report_mode(17)[1] == 1  # the counter wraps at 16
    assert sw.set_player_lights(5, 1) == bytes.fromhex("01 05 00 01 40 40 00 01 40 40 30 02")
    # the bytes BlueRetro sent to a real Pro Controller (zero rumble, padded to 49)
    zero = bytes(8)
    assert sw.set_player_lights(0, 0, rumble=zero, pad_to=49) == SWP["out_lights"]
    assert sw.subcommand(1, sw.SUBCMD_ENABLE_VIBRATION, b"\x01", rumble=zero, pad_to=49) == SWP["out_vibration"]
    assert sw.set_input_report_mode(2, sw.MODE_SIMPLE, rumble=zero, pad_to=49) == SWP["out_mode_3f"]
    assert sw.is_subcommand_ack(SWP["bt21_ack_mode"], 0x03)
    assert sw.is_subcommand_ack(SWP["bt21_ack_lights"], 0x30)
    assert not sw.is_subcommand_ack(SWP["bt21_ack_lights"], 0x03)
    with pytest.raises(ValueError):
        sw.subcommand(0, 3, rumble=b"\x00")


def _usb_switch_responder(written: bytes):
    """A USB Pro Controller as USB-HID-Notes.md describes it: 80 0x -> 81 0x (no reply to 80 04);
    subcommands answered with the captured 0x21 acks."""
    if written[0] == 0x80 and written[1] != 0x04:
        return [bytes([0x81, written[1]]) + bytes(62)]
    if written[0] == 0x01 and written[10] == 0x03:
        return [SWP["bt21_ack_mode"], SWP["usb30_idle"]]
    if written[0] == 0x01 and written[10] == 0x30:
        return [SWP["bt21_ack_lights"], SWP["usb30_idle"]]
    return []


def test_switch_handshake_over_usb_through_the_manager():
    bus, clock = FakeHid(), Clock()
    pad = bus.add(FakePad(info(b"/dev/hidraw5", 0x057E, 0x2009, "000000000001", "Pro Controller"),
                          descriptor=descriptor("switch_pro_usb"), responder=_usb_switch_responder))
    m = GamepadManager(hid_module=bus, clock=clock)
    for _ in range(6):
        states = m.poll()
        clock.t += 0.01
    assert pad.written == [b"\x80\x02", b"\x80\x03", b"\x80\x02", b"\x80\x04",
                           sw.set_input_report_mode(0), sw.set_player_lights(1, 0)]
    assert states[0].connected and states[0].is_neutral
    assert m.pads[device_key(pad.info)].handshake is None  # done
    # the serial of a USB Pro Controller is no identity: the key is the path
    assert "@" in device_key(pad.info)


def test_switch_handshake_over_bluetooth():
    hs = sw.SwitchProHandshake(player=2)
    assert hs.start(0.0) == [b"\x80\x02"]
    assert hs.poll(0.1) == []                              # waiting for a USB answer
    assert hs.poll(0.3) == [sw.set_input_report_mode(0)]   # none: Bluetooth
    assert hs.transport == "bluetooth"
    assert hs.on_report(SWP["bt3f_idle_a"], 0.31) == []    # still simple reports
    assert hs.on_report(SWP["bt21_ack_mode"], 0.32) == [sw.set_player_lights(1, 2)]
    assert hs.full_mode
    assert hs.on_report(SWP["bt21_ack_lights"], 0.33) == [] and hs.done
    # a pad already streaming simple reports skips the USB probe at once; retries then give up
    hs = sw.SwitchProHandshake()
    hs.start(0.0)
    assert hs.on_report(SWP["bt3f_idle_a"], 0.01) == [sw.set_input_report_mode(0)]
    sent = [hs.poll(t) for t in (0.6, 1.2, 1.8, 2.4)]
    assert sent[:3] == [[sw.set_input_report_mode(c)] for c in (1, 2, 3)] and sent[3] == []
    assert hs.done and not hs.full_mode


# --- fuzzing ----------------------------------------------------------------------------------

def _random_reports(rng, n, ids):
    for _ in range(n):
        length = rng.choice([0, 1, 2, 5, 9, 10, 11, 12, 13, 16, 17, 48, 49, 63, 64, 77, 78, 79, 100, 547])
        body = bytes(rng.getrandbits(8) for _ in range(length))
        if body and rng.random() < 0.7:
            body = bytes([rng.choice(ids)]) + body[1:]
        yield body


def _check_reading(reading):
    if reading is None:
        return
    assert isinstance(reading, PadReading)
    for name, raw in reading.axes.items():
        assert math.isfinite(raw) and name in reading.ranges


def _check_state(s: GamepadState):
    assert math.hypot(*s.left_stick) <= 1.0 + 1e-9 and math.hypot(*s.right_stick) <= 1.0 + 1e-9
    assert 0.0 <= s.left_trigger <= 1.0 and 0.0 <= s.right_trigger <= 1.0
    assert s.buttons <= set(cm.BUTTON_NAMES)
    assert s.dpad[0] in (-1, 0, 1) and s.dpad[1] in (-1, 0, 1)


def test_fuzz_parsers_with_random_reports():
    rng = random.Random(20200720)
    parsers = [
        (DualShock4Parser(), [0x01, 0x11, 0x12, 0x19]),
        (DualSenseParser(), [0x01, 0x31]),
        (SwitchProParser(), [0x30, 0x21, 0x3F, 0x81]),
        (DescriptorGamepadParser(descriptor("xbox_series_bt")), [1, 3]),
        (DescriptorGamepadParser(descriptor("xbox_one_s_bt_windows")), [1, 2, 4]),
        (DescriptorGamepadParser(descriptor("xbox_elite2_bt")), [1, 2, 5, 10]),
        (DescriptorGamepadParser(descriptor("ds4_bt"), buttons=BUTTONS_SONY), [1, 0x11]),
    ]
    for parser, ids in parsers:
        cal = PadCalibrator()
        for report in _random_reports(rng, 3000, ids):
            reading = parser.parse(report)
            _check_reading(reading)
            if reading is not None:
                _check_state(cal.process(reading))


def test_fuzz_crc_protected_reports_never_replace_the_last_valid_state():
    """Random bytes, flipped bytes, truncations and wrong IDs after a valid Bluetooth report:
    all are rejected (the CRC catches what length and ID checks let through)."""
    rng = random.Random(7)
    for parser, good in ((DualShock4Parser(), DS4["bt11_a"]), (DualSenseParser(), DS5["bt31_a"])):
        bus, clock = FakeHid(), Clock()
        vid, pid = 0x054C, (0x05C4 if isinstance(parser, DualShock4Parser) else 0x0CE6)
        pad = bus.add(FakePad(info(b"/dev/hidraw1", vid, pid, "11:22:33:44:55:66")))
        pad.push(good)
        m = GamepadManager(hid_module=bus, slots=1, clock=clock)
        first = m.poll()[0]
        assert first.connected and first.is_neutral
        garbage = []
        for _ in range(2000):
            r = bytearray(good)
            kind = rng.random()
            if kind < 0.4:
                for _ in range(rng.randint(1, 4)):
                    r[rng.randrange(1, len(r))] ^= 1 << rng.randrange(8)
            elif kind < 0.6:
                r = r[:rng.randrange(len(r))]
            elif kind < 0.8:
                r[0] = rng.choice([0x00, 0x02, 0x10, 0x30, 0x32, 0xFF])
            else:
                r = bytearray(rng.getrandbits(8) for _ in range(rng.choice([3, 9, 78, 100])))
                if r[0] == 0x01 or r[0] in DualShock4Parser.BT_LENGTHS or r[0] == 0x31:
                    r[0] = 0x00
            garbage.append(bytes(r))
        for chunk in range(0, len(garbage), 100):
            pad.push(*garbage[chunk:chunk + 100])
            state = m.poll()[0]
            assert state == first
        stats = m.pads[device_key(pad.info)]
        assert stats.ignored >= stats.reports - 1 - 5  # a double flip may restore the report


def test_fuzz_descriptor_parser():
    rng = random.Random(11)
    real = [descriptor(n) for n in ("ds4_usb", "ds4_bt", "dualsense_usb", "dualsense_bt", "xbox_series_bt",
                                    "xbox_one_s_bt_windows", "xbox_elite2_bt", "switch_pro_usb")]
    parsed = 0
    for k in range(3000):
        if k % 2:
            raw = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 120)))
        else:
            raw = bytearray(rng.choice(real))
            for _ in range(rng.randint(1, 6)):
                raw[rng.randrange(len(raw))] = rng.getrandbits(8)
            raw = bytes(raw)
        try:
            d = hd.parse_report_descriptor(raw)
        except hd.DescriptorError:
            continue
        parsed += 1
        for rid in (d.report_ids(hd.INPUT) or [0])[:3]:
            for _ in range(3):
                report = bytes([rid]) + bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 80)))
                decoded = d.decode(report)
                if decoded is not None:
                    decoded.buttons()
                    list(decoded.variables())
        try:
            p = DescriptorGamepadParser(raw)
        except hd.DescriptorError:
            continue
        for report in _random_reports(rng, 5, d.report_ids(hd.INPUT) or [0]):
            _check_reading(p.parse(report))
    assert parsed > 100


# --- the control mapping (lmp.md section 9) -----------------------------------------------------

def _pad(lx=0.0, ly=0.0, rx=0.0, ry=0.0, lt=0.0, rt=0.0, buttons=(), ls=False, rs=False):
    return GamepadState(left_stick=(lx, ly), right_stick=(rx, ry), left_trigger=lt, right_trigger=rt,
                        left_stick_pressed=ls, right_stick_pressed=rs, buttons=frozenset(buttons))


def test_tilt_without_roll_moves_without_turning():
    mapper = GamepadMapper()
    for _ in range(90):
        c = mapper.step(_pad(0.0, 1.0))
        assert c.move == pytest.approx((1.0, 0.0)) and c.turn == 0.0 and c.turn_delta == 0.0
    # stick right = move to the character's right (heading frame: y is left)
    assert mapper.step(_pad(1.0, 0.0)).move == pytest.approx((0.0, -1.0))
    # a steady tilt with 8-bit stick noise (a DS4 is 8-bit: 1/127 per count) does not turn
    rng = np.random.default_rng(3)
    mapper, total = GamepadMapper(), 0.0
    for _ in range(600):
        x, y = 0.7 + rng.integers(-1, 2) / 127, 0.7 + rng.integers(-1, 2) / 127
        total += mapper.step(_pad(x, y)).turn_delta
    assert abs(total) < 0.05


def test_rolling_the_stick_a_full_circle_turns_a_full_circle():
    for direction in (1, -1):
        mapper, total, turns = GamepadMapper(), 0.0, []
        steps = 40
        for k in range(steps + 1):
            a = direction * 2 * math.pi * k / steps
            c = mapper.step(_pad(math.cos(a), math.sin(a)), dt=1 / 30)
            total += c.turn_delta
            turns.append(c.turn)
        for _ in range(30):  # the rate limit spreads the turn; let it finish
            c = mapper.step(_pad(), dt=1 / 30)
            total += c.turn_delta
            turns.append(c.turn)
        assert total == pytest.approx(direction * 2 * math.pi, abs=1e-9)
        assert max(abs(t) for t in turns) <= 1.0
        assert all(math.copysign(1, t) == direction for t in turns if t)
    # a quick flick through the centre is not a roll
    mapper = GamepadMapper()
    mapper.step(_pad(-1.0, 0.0))
    assert mapper.step(_pad(1.0, 0.0)).turn_delta == 0.0


def test_real_stick_roll_from_a_switch_pro_controller_turns_as_much_as_the_stick_rolled():
    """54 consecutive real 0x3F reports of a left stick rolled almost twice round."""
    parser, cal = SwitchProParser(), PadCalibrator()
    for k in sorted(SWP):
        if k.startswith("bt3f_idle"):
            cal.process(parser.parse(SWP[k]))
    states = [cal.process(parser.parse(SWP[k])) for k in sorted(SWP) if k.startswith("bt3f_roll")]
    tilted = [s.left_stick for s in states if math.hypot(*s.left_stick) >= 0.5]
    rolled = np.unwrap([math.atan2(y, x) for x, y in tilted])
    expected = rolled[-1] - rolled[0]
    assert expected > 1.5 * 2 * math.pi  # counter-clockwise seen with y up: a left turn
    mapper, total = GamepadMapper(), 0.0
    for s in states + [GamepadState.neutral()] * 120:
        total += mapper.step(s, dt=1 / 60).turn_delta
    assert total == pytest.approx(expected, abs=1e-6)


def test_triggers_spin_sprint_and_buttons():
    c, _ = map_gamepad(_pad(lt=1.0))
    assert c.spin == 1.0
    c, _ = map_gamepad(_pad(rt=0.5))
    assert c.spin == -0.5
    c, _ = map_gamepad(_pad(lt=0.7, rt=0.7))
    assert c.spin == 0.0 and c.move == (0.0, 0.0)
    c, _ = map_gamepad(_pad(ly=1.0, ls=True))
    assert c.sprint == 1.0 and c.move_x == pytest.approx(1.0)
    c, _ = map_gamepad(_pad(buttons={"south", "west", "east"}))
    assert (c.hold, c.shoot, c.steal) == (1.0, 1.0, 1.0)
    c, _ = map_gamepad(_pad(buttons={"north"}))
    assert (c.hold, c.shoot, c.steal) == (0.0, 0.0, 0.0)
    c, _ = map_gamepad(_pad(buttons={"right_shoulder"}), config=MappingConfig(hold_button="right_shoulder"))
    assert c.hold == 1.0


def test_right_stick_is_the_interaction_vector_and_pressed_sets_dribble_height_and_frequency():
    c, mem = map_gamepad(_pad(rx=-1.0))
    assert c.interaction == pytest.approx((0.0, 1.0))   # stick left: dribble on the left
    c, mem = map_gamepad(_pad(ry=-0.5), mem)
    assert c.interaction == pytest.approx((-0.5, 0.0))  # stick down: behind the body
    assert (c.dribble_height, c.dribble_frequency) == (0.5, 0.5)
    # pressed and pushed up for 0.25 s, then right for 0.2 s: height and frequency change, I stays
    for _ in range(15):
        c, mem = map_gamepad(_pad(ry=1.0, rs=True), mem, dt=1 / 60)
    assert c.dribble_height == pytest.approx(0.75) and c.interaction == pytest.approx((-0.5, 0.0))
    for _ in range(12):
        c, mem = map_gamepad(_pad(rx=1.0, rs=True), mem, dt=1 / 60)
    assert c.dribble_frequency == pytest.approx(0.7) and c.dribble_height == pytest.approx(0.75)
    for _ in range(200):
        c, mem = map_gamepad(_pad(ry=1.0, rs=True), mem, dt=1 / 60)
    assert c.dribble_height == 1.0  # clamped
    # released: the settings stay, I follows the stick again
    c, mem = map_gamepad(_pad(rx=0.3), mem)
    assert c.dribble_height == 1.0 and c.dribble_frequency == pytest.approx(0.7)
    assert c.interaction == pytest.approx((0.0, -0.3))


def test_camera_relative_move_and_unplugged_pad():
    c, _ = map_gamepad(_pad(0.0, 1.0), relative_yaw=math.pi / 2)
    assert c.move == pytest.approx((0.0, 1.0), abs=1e-12)   # stick up = the camera's forward = left
    c, mem = map_gamepad(_pad(0.0, 1.0, ry=1.0, rs=True), dt=0.5)
    c, mem2 = map_gamepad(GamepadState.neutral(connected=False), mem)
    assert c.move == (0.0, 0.0) and c.turn == 0.0 and c.dribble_height == pytest.approx(1.0)
    assert mem2.stick_angle is None and mem2.pending_turn == 0.0


def test_controls_dataclass():
    n = Controls.neutral()
    assert n.move == (0.0, 0.0) and n.dribble_height == 0.5 and n.dribble_frequency == 0.5
    assert all(isinstance(v, float) for k, v in n.as_dict().items() if k != "turn_delta")
    assert n.turn_delta is None and Controls(turn=0.5).turn_delta is None  # the consumer integrates turn
    assert map_gamepad(GamepadState.neutral())[0].turn_delta == 0.0       # the mappers always set it
    c = Controls.from_dict({"move_x": 0.5, "turn": 1.0, "bogus": 3}, dt=0.1)
    assert c.move_x == 0.5 and c.turn_delta == pytest.approx(TURN_RATE_MAX * 0.1)
    curves = pytest.importorskip("addon.core.control_curves")
    assert set(curves.CHANNEL_NAMES) <= set(n.as_dict())  # a keyed performance maps onto Controls
    for name, (low, high, neutral) in curves.CHANNELS.items():
        assert getattr(n, name) == neutral


def test_keyboard_mapping():
    c, _ = map_keyboard({"W"})
    assert c.move == pytest.approx((1.0, 0.0)) and c.turn == 0.0
    c, _ = map_keyboard({"w", "d"})
    assert c.move == pytest.approx((math.sqrt(0.5), -math.sqrt(0.5)))
    c, _ = map_keyboard({"W", "S"})
    assert c.move == (0.0, 0.0)
    c, _ = map_keyboard({"LEFT_SHIFT", "W"})
    assert c.sprint == 1.0
    c, _ = map_keyboard({"Q"}, dt=0.1)
    assert c.turn == pytest.approx(0.5) and c.turn_delta == pytest.approx(0.5 * TURN_RATE_MAX * 0.1)
    c, _ = map_keyboard({"E"})
    assert c.turn < 0
    c, _ = map_keyboard({"LEFT_ARROW"})
    assert c.interaction == pytest.approx((0.0, 1.0))
    c, _ = map_keyboard({"UP_ARROW", "RIGHT_ARROW"})
    assert c.interaction == pytest.approx((math.sqrt(0.5), -math.sqrt(0.5)))
    c, _ = map_keyboard({"SPACE", "H", "F"})
    assert (c.shoot, c.hold, c.steal) == (1.0, 1.0, 1.0)
    assert map_keyboard({"R"})[0].spin == 1.0 and map_keyboard({"T"})[0].spin == -1.0
    kb = KeyboardMapper()
    for _ in range(30):
        c = kb.step({"LEFT_CTRL", "UP_ARROW"}, dt=1 / 60)
    assert c.dribble_height == pytest.approx(1.0) and c.interaction == (0.0, 0.0)
    c = kb.step(set())
    assert c.dribble_height == pytest.approx(1.0)
    # holding Q for a second turns key_turn of a full circle
    kb, total = KeyboardMapper(), 0.0
    for _ in range(30):
        total += kb.step({"Q"}, dt=1 / 30).turn_delta
    assert total == pytest.approx(0.5 * 2 * math.pi)
    assert map_keyboard(set())[0] == Controls(turn_delta=0.0)


# --- layering ------------------------------------------------------------------------------------

def _imports(path):
    tree = ast.parse(Path(path).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_layering():
    assert not _imports(REPO / "addon/core/control_mapping.py") & {"hid", "bpy"}
    for path in (REPO / "addon/devices").glob("*.py"):
        assert "bpy" not in _imports(path), path
    assert {"hid"} <= _imports(REPO / "addon/devices/manager.py")  # the only hidapi user
    for path in (REPO / "addon/devices").glob("*.py"):
        if path.name != "manager.py":
            assert "hid" not in _imports(path), path
