"""Report parsers: raw input report bytes -> `PadReading` (or None for a report to ignore).

Dedicated parsers for the pads whose useful reports are not (fully) described by their report
descriptor, and a descriptor-driven parser for everything else:

- Sony DualShock 4 (054C:05C4, 09CC, 0BA0 USB dongle): report 0x01 (USB, 64 bytes, and the
  reduced Bluetooth report, 10 bytes) and the Bluetooth reports 0x11..0x19 (state at offset 3,
  CRC-32 at the end). Layout: hid-playstation / hid-sony in Linux, the hid-tools PS4Controller
  (battery at 30 USB / 32 BT, touchpad at 33 / 35), checked against the descriptors in
  tests/data/hid.
- Sony DualSense (054C:0CE6) and DualSense Edge (054C:0DF2): report 0x01 (USB, 64 bytes; the
  reduced Bluetooth report has the DualShock 4 layout) and Bluetooth 0x31 (state at offset 2,
  CRC-32 at the end). Layout: struct dualsense_input_report of Linux hid-playstation.
- Nintendo Switch Pro Controller (057E:2009): the standard full report 0x30 (and the state part
  of 0x21 subcommand replies): buttons in bytes 3..5, 12-bit sticks packed in bytes 6..11
  (dekuNukem's bluetooth_hid_notes.md "Standard input report"), and the simple report 0x3F
  (buttons, hat, 16-bit sticks; SDL's SwitchSimpleStatePacket_t). 0x3F is converted to the
  12-bit scale of 0x30 so one calibration serves both modes.
- Any other HID gamepad, Xbox controllers over Bluetooth (045E:02E0, 02FD, 0B05, 0B13, 0B20, ...)
  included: `DescriptorGamepadParser` finds Generic Desktop X / Y / Z / Rx / Ry / Rz / Slider /
  Hat switch, Simulation Accelerator / Brake and the Button page in the report descriptor.

Sony Bluetooth CRC: CRC-32 (zlib's) over the byte 0xA1 (the Bluetooth HIDP "data | input"
header) followed by the report without its last 4 bytes, stored little-endian in those 4
bytes (hid-playstation ps_check_crc32 with PS_INPUT_CRC32_SEED 0xA1).
"""
from __future__ import annotations

import zlib

from . import hid_descriptor as hd
from .calibration import PadReading, dpad_buttons, dpad_from_buttons

SONY_VID = 0x054C
DS4_PIDS = frozenset({0x05C4, 0x09CC, 0x0BA0})
DUALSENSE_PIDS = frozenset({0x0CE6, 0x0DF2})
DUALSENSE_EDGE_PID = 0x0DF2
NINTENDO_VID = 0x057E
SWITCH_PRO_PID = 0x2009
MICROSOFT_VID = 0x045E
# Xbox controllers that present HID over Bluetooth (Linux hid-microsoft / xpadneo IDs).
XBOX_BT_PIDS = frozenset({0x02E0, 0x02FD, 0x0B05, 0x0B13, 0x0B20, 0x0B21, 0x0B22})

HAT_DIRECTIONS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))


def hat8(value: int) -> tuple:
    """0..7 clockwise from up -> (dx, dy) with y up; anything else (8 = released) -> (0, 0)."""
    return HAT_DIRECTIONS[value] if 0 <= value < 8 else (0, 0)


def sony_crc_ok(report: bytes) -> bool:
    if len(report) < 5:
        return False
    crc = zlib.crc32(report[:-4], zlib.crc32(b"\xa1"))
    return crc == int.from_bytes(report[-4:], "little")


# Buttons ------------------------------------------------------------------------------------

def _bits(byte: int, names) -> set:
    return {name for bit, name in enumerate(names) if name and byte & (1 << bit)}


_SONY_B0 = (None, None, None, None, "west", "south", "east", "north")  # low nibble: hat
_SONY_B1 = ("left_shoulder", "right_shoulder", "left_trigger", "right_trigger",
            "select", "start", "left_stick", "right_stick")
_SONY_B2 = ("home", "touchpad", "mute")


def _sony_buttons(b0: int, b1: int, b2: int, mute: bool) -> tuple:
    buttons = _bits(b0, _SONY_B0) | _bits(b1, _SONY_B1) | _bits(b2 & (0x07 if mute else 0x03), _SONY_B2)
    dpad = hat8(b0 & 0x0F)
    return frozenset(buttons | dpad_buttons(*dpad)), dpad


_BYTE_RANGE = ((0, 255), (255, 0))  # x: 0 = left; y: 0 = up (HID: y grows downwards)


def _sony_reading(lx, ly, rx, ry, lt, rt, buttons, dpad) -> PadReading:
    xr, yr = _BYTE_RANGE
    return PadReading(
        axes={"lx": lx, "ly": ly, "rx": rx, "ry": ry, "lt": lt, "rt": rt},
        ranges={"lx": xr, "ly": yr, "rx": xr, "ry": yr, "lt": (0, 255), "rt": (0, 255)},
        buttons=buttons, dpad=dpad)


class DualShock4Parser:
    """DualShock 4: USB / dongle report 0x01, reduced Bluetooth 0x01, Bluetooth 0x11..0x19."""

    name = "DualShock 4"
    # Bluetooth report lengths (report ID included), from the Bluetooth report descriptor.
    BT_LENGTHS = {0x11: 78, 0x12: 142, 0x13: 206, 0x14: 270, 0x15: 334, 0x16: 398, 0x17: 462,
                  0x18: 526, 0x19: 547}
    MUTE = False

    def __init__(self, check_crc: bool = True):
        self.check_crc = check_crc
        self.transport = None  # "usb" / "bluetooth" once a report shows it

    def _state(self, r: bytes, c: int) -> PadReading:
        # c: offset of left stick X. Then Y, right X, right Y, 3 button bytes, L2, R2.
        buttons, dpad = _sony_buttons(r[c + 4], r[c + 5], r[c + 6], self.MUTE)
        return _sony_reading(r[c], r[c + 1], r[c + 2], r[c + 3], r[c + 7], r[c + 8], buttons, dpad)

    def parse(self, report: bytes):
        r = bytes(report)
        if not r:
            return None
        rid = r[0]
        if rid == 0x01:
            if len(r) >= 64:
                self.transport = "usb"
            elif len(r) >= 10:
                self.transport = "bluetooth"
            else:
                return None
            return self._state(r, 1)
        if rid in self.BT_LENGTHS:
            n = self.BT_LENGTHS[rid]
            if len(r) < n:
                return None
            r = r[:n]
            if not r[1] & 0x80:  # no controller state in this packet (audio only)
                return None
            if self.check_crc and not sony_crc_ok(r):
                return None
            self.transport = "bluetooth"
            return self._state(r, 3)
        return None


class DualSenseParser:
    """DualSense / DualSense Edge: USB report 0x01, reduced Bluetooth 0x01, Bluetooth 0x31."""

    name = "DualSense"
    BT_FULL = 0x31
    BT_LENGTH = 78

    def __init__(self, edge: bool = False, check_crc: bool = True):
        self.edge = edge
        self.check_crc = check_crc
        self.transport = None
        if edge:
            self.name = "DualSense Edge"

    @staticmethod
    def _common(r: bytes, c: int) -> PadReading:
        # struct dualsense_input_report: x, y, rx, ry, z (L2), rz (R2), seq, buttons[4], ...
        buttons, dpad = _sony_buttons(r[c + 7], r[c + 8], r[c + 9], True)
        return _sony_reading(r[c], r[c + 1], r[c + 2], r[c + 3], r[c + 4], r[c + 5], buttons, dpad)

    def parse(self, report: bytes):
        r = bytes(report)
        if not r:
            return None
        rid = r[0]
        if rid == 0x01:
            if len(r) >= 64:
                self.transport = "usb"
                return self._common(r, 1)
            if len(r) >= 10:  # the reduced Bluetooth report: DualShock 4 layout
                self.transport = "bluetooth"
                buttons, dpad = _sony_buttons(r[5], r[6], r[7], False)
                return _sony_reading(r[1], r[2], r[3], r[4], r[8], r[9], buttons, dpad)
            return None
        if rid == self.BT_FULL:
            if len(r) < self.BT_LENGTH:
                return None
            r = r[:self.BT_LENGTH]
            if self.check_crc and not sony_crc_ok(r):
                return None
            self.transport = "bluetooth"
            return self._common(r, 2)
        return None


# Nintendo -----------------------------------------------------------------------------------

_SW_RIGHT = ("west", "north", "south", "east", None, None, "right_shoulder", "right_trigger")  # Y X B A SR SL R ZR
_SW_SHARED = ("select", "start", "right_stick", "left_stick", "home", "capture", None, None)   # - + RS LS Home Capture
_SW_LEFT = ("dpad_down", "dpad_up", "dpad_right", "dpad_left", None, None, "left_shoulder", "left_trigger")
_SW_SIMPLE_0 = ("south", "east", "west", "north", "left_shoulder", "right_shoulder", "left_trigger",
                "right_trigger")                                                              # B A Y X L R ZL ZR
_SW_SIMPLE_1 = ("select", "start", "left_stick", "right_stick", "home", "capture", None, None)

# Nominal 12-bit stick travel when the factory calibration is not read: hid-nintendo's defaults
# (DFLT_STICK_CAL_CEN 2000, MIN 500, MAX 3500); observed extremes widen it.
SWITCH_STICK_MIN, SWITCH_STICK_MAX = 500, 3500


class SwitchProParser:
    """Switch Pro Controller: full report 0x30 (and 0x21 / 0x31..0x33 state) and simple 0x3F."""

    name = "Switch Pro Controller"
    FULL_REPORTS = (0x30, 0x21, 0x31, 0x32, 0x33)

    def __init__(self):
        self.mode = None  # "full" / "simple" once reports arrive

    @staticmethod
    def _reading(lx, ly, rx, ry, buttons, dpad) -> PadReading:
        span = (SWITCH_STICK_MIN, SWITCH_STICK_MAX)  # both axes grow right / up on the 0x30 scale
        lt = 1.0 if "left_trigger" in buttons else 0.0
        rt = 1.0 if "right_trigger" in buttons else 0.0
        return PadReading(
            axes={"lx": lx, "ly": ly, "rx": rx, "ry": ry, "lt": lt, "rt": rt},
            ranges={"lx": span, "ly": span, "rx": span, "ry": span, "lt": (0.0, 1.0), "rt": (0.0, 1.0)},
            buttons=frozenset(buttons), dpad=dpad)

    def parse(self, report: bytes):
        r = bytes(report)
        if not r:
            return None
        rid = r[0]
        if rid in self.FULL_REPORTS and len(r) >= 13:
            self.mode = "full"
            buttons = _bits(r[3], _SW_RIGHT) | _bits(r[4], _SW_SHARED) | _bits(r[5], _SW_LEFT)
            lx = r[6] | (r[7] & 0x0F) << 8
            ly = r[7] >> 4 | r[8] << 4
            rx = r[9] | (r[10] & 0x0F) << 8
            ry = r[10] >> 4 | r[11] << 4
            return self._reading(lx, ly, rx, ry, buttons, dpad_from_buttons(buttons))
        if rid == 0x3F and len(r) >= 12:
            self.mode = "simple"
            dpad = hat8(r[3])
            buttons = _bits(r[1], _SW_SIMPLE_0) | _bits(r[2], _SW_SIMPLE_1) | dpad_buttons(*dpad)

            def u16(i):
                return r[i] | r[i + 1] << 8
            # 16-bit, y growing downwards: x = x12 << 4, y = 0xFFFF - (y12 << 4) (as the 0x21 replies
            # of the same pad show); back to the 12-bit, y-up scale of report 0x30.
            return self._reading(u16(4) >> 4, (0xFFFF - u16(6)) >> 4, u16(8) >> 4, (0xFFFF - u16(10)) >> 4,
                                 buttons, dpad)
        return None


# Descriptor-driven --------------------------------------------------------------------------

# Button page numbers -> names, per family.
BUTTONS_SONY = {1: "west", 2: "south", 3: "east", 4: "north", 5: "left_shoulder", 6: "right_shoulder",
                7: "left_trigger", 8: "right_trigger", 9: "select", 10: "start", 11: "left_stick",
                12: "right_stick", 13: "home", 14: "touchpad", 15: "mute"}
# Xbox over Bluetooth, current ("Linux mode") firmware, 15 buttons; also the Android / Linux
# HID gamepad order (A B C X Y Z L1 R1 L2 R2 Select Start Mode ThumbL ThumbR). xpadneo's
# button bitmap (docs/descriptors/xbe2_linux.md): A 1, B 2, X 4, Y 5, LB 7, RB 8, Menu 12,
# Xbox 13, LS 14, RS 15; View is button 11 on the Series pads, AC Back on the Elite 2.
BUTTONS_XBOX_BT = {1: "south", 2: "east", 4: "west", 5: "north", 7: "left_shoulder", 8: "right_shoulder",
                   9: "left_trigger", 10: "right_trigger", 11: "select", 12: "start", 13: "home",
                   14: "left_stick", 15: "right_stick"}
# Xbox One S "Windows mode" firmware (10 buttons, the XInput order) and most DirectInput pads.
BUTTONS_XINPUT = {1: "south", 2: "east", 3: "west", 4: "north", 5: "left_shoulder", 6: "right_shoulder",
                  7: "select", 8: "start", 9: "left_stick", 10: "right_stick"}
USAGE_BUTTONS = {hd.CONSUMER_AC_BACK: "select", hd.CONSUMER_AC_HOME: "home", hd.CONSUMER_RECORD: "capture",
                 hd.GD_SYS_MAIN_MENU: "home", hd.GD_START: "start", hd.GD_SELECT: "select",
                 hd.GD_DPAD_UP: "dpad_up", hd.GD_DPAD_DOWN: "dpad_down", hd.GD_DPAD_LEFT: "dpad_left",
                 hd.GD_DPAD_RIGHT: "dpad_right"}

_AXIS_USAGES = (hd.GD_X, hd.GD_Y, hd.GD_Z, hd.GD_RX, hd.GD_RY, hd.GD_RZ, hd.GD_SLIDER, hd.GD_DIAL,
                hd.SIM_ACCELERATOR, hd.SIM_BRAKE)


class GamepadLayout:
    """Which descriptor fields are the sticks, triggers, hat and buttons of a gamepad.

    axes     role -> (report ID, field, value index); roles lx ly rx ry lt rt, or "lrt" for one
             combined trigger axis (left trigger towards the logical minimum)
    hat      (report ID, field, value index) or None
    buttons  Button page number -> name; usage_buttons: other usages -> name
    reports  the input report IDs that carry any of it
    """

    def __init__(self, axes, hat, buttons, usage_buttons, reports, found):
        self.axes, self.hat, self.buttons = axes, hat, buttons
        self.usage_buttons, self.reports, self.found = usage_buttons, reports, found

    @classmethod
    def from_descriptor(cls, desc: hd.ReportDescriptor, buttons=None):
        fields = [f for f in desc.fields if f.report_type == hd.INPUT and not f.constant]
        in_app = [f for f in fields if f.application in hd.GAMEPAD_APPLICATIONS]
        fields = in_app or fields
        found = {}     # usage -> (report ID, field, index)
        n_buttons = 0
        has_usage_buttons = set()
        for f in fields:
            if not f.variable:
                if f.usage_range and f.usage_range[0] >> 16 == hd.PAGE_BUTTON:
                    n_buttons = max(n_buttons, f.usage_range[1] & 0xFFFF)
                continue
            for i in range(f.count):
                u = f.usage_at(i)
                if u >> 16 == hd.PAGE_BUTTON:
                    n_buttons = max(n_buttons, u & 0xFFFF)
                elif u in USAGE_BUTTONS:
                    has_usage_buttons.add(u)
                elif u not in found:
                    found[u] = (f.report_id, f, i)
        if hd.GD_X not in found or hd.GD_Y not in found:
            return None
        axes = {"lx": found[hd.GD_X], "ly": found[hd.GD_Y]}

        def same_scale(u):
            f, fx = found[u][1], found[hd.GD_X][1]
            return f.bit_size == fx.bit_size and (f.logical_min, f.logical_max) == (fx.logical_min, fx.logical_max)

        def same_item(u):
            return found[u][1] is found[hd.GD_X][1]

        pairs = [p for p in ((hd.GD_Z, hd.GD_RZ), (hd.GD_RX, hd.GD_RY)) if p[0] in found and p[1] in found]

        def score(p):  # the right stick: same resolution as X / Y, then same main item, then Z / Rz
            return (2 * same_scale(p[0]) + same_item(p[0]), p == (hd.GD_Z, hd.GD_RZ))

        triggers = None
        if hd.SIM_BRAKE in found and hd.SIM_ACCELERATOR in found:
            triggers = (hd.SIM_BRAKE, hd.SIM_ACCELERATOR)
            right = (hd.GD_Z, hd.GD_RZ) if (hd.GD_Z, hd.GD_RZ) in pairs else (pairs[0] if pairs else None)
        else:
            right = max(pairs, key=score) if pairs else None
            others = [p for p in pairs if p != right]
            if others:
                triggers = others[0]
        if right is not None:
            axes["rx"], axes["ry"] = found[right[0]], found[right[1]]
        if triggers is not None:
            axes["lt"], axes["rt"] = found[triggers[0]], found[triggers[1]]
        elif right == (hd.GD_RX, hd.GD_RY) and hd.GD_Z in found:
            axes["lrt"] = found[hd.GD_Z]  # XInput over HID: both triggers on Z
        elif hd.GD_SLIDER in found and hd.GD_DIAL in found:
            axes["lt"], axes["rt"] = found[hd.GD_SLIDER], found[hd.GD_DIAL]
        hat = found.get(hd.GD_HAT)
        if buttons is None:
            buttons = BUTTONS_XBOX_BT if n_buttons >= 15 else BUTTONS_XINPUT
        usage_buttons = {u: USAGE_BUTTONS[u] for u in has_usage_buttons}
        reports = sorted({ref[0] for ref in list(axes.values()) + ([hat] if hat else [])}
                         | {f.report_id for f in fields if (not f.variable and f.usage_range)
                            or any((f.usage_at(i) >> 16) == hd.PAGE_BUTTON or f.usage_at(i) in USAGE_BUTTONS
                                   for i in range(f.count))})
        return cls(axes, hat, dict(buttons), usage_buttons, reports, found)


def _axis_range(f: hd.ReportField, role: str) -> tuple:
    lo, hi = f.logical_min, f.logical_max
    if role in ("ly", "ry"):
        return (hi, lo)  # HID: Y, Rz, Ry grow downwards; +1 is up
    return (lo, hi)


class DescriptorGamepadParser:
    """Any HID gamepad, from its report descriptor. Reports with different IDs each update the
    part of the state they carry (e.g. the Xbox guide button in its own report)."""

    def __init__(self, descriptor: bytes, buttons=None, name: str = "HID gamepad"):
        self.descriptor = hd.parse_report_descriptor(descriptor)
        self.layout = GamepadLayout.from_descriptor(self.descriptor, buttons)
        if self.layout is None:
            raise hd.DescriptorError("no gamepad in this descriptor (no Generic Desktop X and Y input)")
        self.name = name
        self._axes = {}
        self._ranges = {}
        self._hat = (0, 0)
        self._buttons_by_report = {}

    def parse(self, report: bytes):
        decoded = self.descriptor.decode(report)
        if decoded is None or decoded.report_id not in self.layout.reports:
            return None
        rid = decoded.report_id
        values = {id(f): vals for f, vals in decoded.values}
        for role, (ref_rid, f, i) in self.layout.axes.items():
            if ref_rid != rid:
                continue
            raw = values[id(f)][i]
            if not f.in_range(raw):
                continue  # a null / out-of-range value keeps the previous one
            if role == "lrt":
                center = (f.logical_min + f.logical_max) / 2.0
                self._axes["lt"], self._ranges["lt"] = max(0.0, center - raw), (0.0, center - f.logical_min)
                self._axes["rt"], self._ranges["rt"] = max(0.0, raw - center), (0.0, f.logical_max - center)
            else:
                self._axes[role], self._ranges[role] = raw, _axis_range(f, role)
        if self.layout.hat and self.layout.hat[0] == rid:
            _, f, i = self.layout.hat
            self._hat = hd.hat_direction(values[id(f)][i], f)
        active = decoded.active_usages()
        names = set()
        for u in active:
            if u >> 16 == hd.PAGE_BUTTON:
                name = self.layout.buttons.get(u & 0xFFFF)
            else:
                name = self.layout.usage_buttons.get(u)
            if name:
                names.add(name)
        self._buttons_by_report[rid] = names
        buttons = set().union(*self._buttons_by_report.values())
        hat_names = dpad_buttons(*self._hat)
        dpad = self._hat if self._hat != (0, 0) else dpad_from_buttons(buttons)
        return PadReading(axes=dict(self._axes), ranges=dict(self._ranges),
                          buttons=frozenset(buttons | hat_names), dpad=dpad)


# The Xbox Series X|S controller's Bluetooth descriptor (045E:0B13, 283 bytes; xpadneo
# docs/descriptors/xbxs.md), used for Xbox pads when the platform cannot read the descriptor.
XBOX_BT_FALLBACK_DESCRIPTOR = bytes.fromhex(
    "05010905a10185010901a10009300931150027ffff0000950275108102c00901a10009320935150027ffff0000950275"
    "108102c0050209c5150026ff039501750a810215002500750695018103050209c4150026ff039501750a810215002500"
    "75069501810305010939150125083500463b016614007504950181427504950115002500350045006500810305091901"
    "290f150025017501950f810215002500750195018103050c0ab200150025019501750181021500250075079501810305"
    "0f09218503a102099715002501750495019102150025007504950191030970150025647508950491020950660110550e"
    "150026ff0075089501910209a7150026ff0075089501910265005500097c150026ff00750895019102c0c0")


def identify_parser(vendor_id: int, product_id: int, descriptor: bytes | None = None):
    """The parser for a device, or None when it is not a gamepad we can read."""
    if vendor_id == SONY_VID and product_id in DS4_PIDS:
        return DualShock4Parser()
    if vendor_id == SONY_VID and product_id in DUALSENSE_PIDS:
        return DualSenseParser(edge=product_id == DUALSENSE_EDGE_PID)
    if vendor_id == NINTENDO_VID and product_id == SWITCH_PRO_PID:
        return SwitchProParser()
    xbox = vendor_id == MICROSOFT_VID
    name = "Xbox controller" if xbox else "HID gamepad"
    buttons = BUTTONS_SONY if vendor_id == SONY_VID else None
    if descriptor:
        try:
            hd.parse_report_descriptor(descriptor)
        except hd.DescriptorError:
            pass  # unreadable: an Xbox pad still gets the built-in descriptor below
        else:
            try:
                return DescriptorGamepadParser(descriptor, buttons=buttons, name=name)
            except hd.DescriptorError:
                return None  # a readable descriptor without a gamepad (a keyboard collection, ...)
    if xbox and product_id in XBOX_BT_PIDS:
        return DescriptorGamepadParser(XBOX_BT_FALLBACK_DESCRIPTOR, name=name)
    return None


__all__ = ["DualShock4Parser", "DualSenseParser", "SwitchProParser", "DescriptorGamepadParser", "GamepadLayout",
           "identify_parser", "sony_crc_ok", "hat8", "BUTTONS_SONY", "BUTTONS_XBOX_BT", "BUTTONS_XINPUT",
           "XBOX_BT_FALLBACK_DESCRIPTOR", "SONY_VID", "DS4_PIDS", "DUALSENSE_PIDS", "NINTENDO_VID",
           "SWITCH_PRO_PID", "MICROSOFT_VID", "XBOX_BT_PIDS"]
