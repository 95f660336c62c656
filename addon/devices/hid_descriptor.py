"""HID report descriptors: items, fields, and decoding raw reports with them (no hidapi needed).

Written from the Device Class Definition for HID 1.11 (section 6.2.2, report descriptor items):
a short item is one prefix byte (bits 0-1 data size 0 / 1 / 2 / 4 bytes, bits 2-3 type main /
global / local, bits 4-7 tag) followed by its little-endian data; 0xFE starts a long item
(data size, tag, data), which no gamepad uses and is skipped. Global items (usage page, logical /
physical extent, unit, report size / count / ID) persist until changed and are saved / restored
by Push / Pop; local items (usages, usage ranges) apply to the next main item only. Each Input /
Output / Feature main item adds report_count fields of report_size bits to its report, in
order, the bits packed little-endian after the report ID byte (present as soon as any Report ID
item occurs). Logical minimum is signed; logical maximum is read as signed only when the minimum
is negative (the Linux hid-core rule, which real descriptors such as `15 00 25 FF` rely on).
A field is signed when its logical minimum is negative. A variable field's value outside its
logical range is its null state (hat switches at rest), whatever the null-state flag says.
"""
from __future__ import annotations

from dataclasses import dataclass, field

# Usage pages and usages (HID Usage Tables 1.3) that gamepads use.
PAGE_GENERIC_DESKTOP = 0x01
PAGE_SIMULATION = 0x02
PAGE_KEYBOARD = 0x07
PAGE_BUTTON = 0x09
PAGE_CONSUMER = 0x0C


def usage(page: int, uid: int) -> int:
    """An extended usage: page in the high 16 bits."""
    return ((page & 0xFFFF) << 16) | (uid & 0xFFFF)


GD_POINTER = usage(1, 0x01)
GD_JOYSTICK = usage(1, 0x04)
GD_GAMEPAD = usage(1, 0x05)
GD_MULTI_AXIS = usage(1, 0x08)
GD_X, GD_Y, GD_Z = usage(1, 0x30), usage(1, 0x31), usage(1, 0x32)
GD_RX, GD_RY, GD_RZ = usage(1, 0x33), usage(1, 0x34), usage(1, 0x35)
GD_SLIDER, GD_DIAL, GD_WHEEL = usage(1, 0x36), usage(1, 0x37), usage(1, 0x38)
GD_HAT = usage(1, 0x39)
GD_START, GD_SELECT = usage(1, 0x3D), usage(1, 0x3E)
GD_SYS_MAIN_MENU = usage(1, 0x85)
GD_DPAD_UP, GD_DPAD_DOWN = usage(1, 0x90), usage(1, 0x91)
GD_DPAD_RIGHT, GD_DPAD_LEFT = usage(1, 0x92), usage(1, 0x93)
SIM_ACCELERATOR, SIM_BRAKE = usage(2, 0xC4), usage(2, 0xC5)
CONSUMER_RECORD = usage(0x0C, 0xB2)
CONSUMER_AC_HOME = usage(0x0C, 0x223)
CONSUMER_AC_BACK = usage(0x0C, 0x224)

GAMEPAD_APPLICATIONS = (GD_GAMEPAD, GD_JOYSTICK, GD_MULTI_AXIS)

USAGE_NAMES = {
    GD_X: "X", GD_Y: "Y", GD_Z: "Z", GD_RX: "Rx", GD_RY: "Ry", GD_RZ: "Rz",
    GD_SLIDER: "Slider", GD_DIAL: "Dial", GD_WHEEL: "Wheel", GD_HAT: "Hat switch",
    SIM_ACCELERATOR: "Accelerator", SIM_BRAKE: "Brake",
}

INPUT, OUTPUT, FEATURE = "input", "output", "feature"
_MAIN_TAGS = {0x8: INPUT, 0x9: OUTPUT, 0xB: FEATURE}

# Limits against hostile or broken descriptors.
MAX_DESCRIPTOR_BYTES = 64 * 1024
MAX_REPORT_BITS = 8 * 16384
MAX_DEPTH = 64
MAX_USAGES_PER_ITEM = 4096


class DescriptorError(ValueError):
    """The bytes are not a usable HID report descriptor."""


@dataclass(frozen=True)
class Item:
    offset: int
    kind: str       # "main", "global", "local", "reserved", "long"
    tag: int
    size: int
    data: bytes

    @property
    def unsigned(self) -> int:
        return int.from_bytes(self.data, "little", signed=False)

    @property
    def signed(self) -> int:
        return int.from_bytes(self.data, "little", signed=True) if self.data else 0


_KINDS = ("main", "global", "local", "reserved")


def iter_items(descriptor: bytes):
    """The items of a descriptor, in order; DescriptorError on a truncated item."""
    data = bytes(descriptor)
    if len(data) > MAX_DESCRIPTOR_BYTES:
        raise DescriptorError(f"descriptor of {len(data)} bytes is larger than {MAX_DESCRIPTOR_BYTES}")
    i = 0
    while i < len(data):
        prefix = data[i]
        if prefix == 0xFE:  # long item
            if i + 3 > len(data):
                raise DescriptorError(f"truncated long item at byte {i}")
            size, tag = data[i + 1], data[i + 2]
            if i + 3 + size > len(data):
                raise DescriptorError(f"truncated long item at byte {i}")
            yield Item(i, "long", tag, size, data[i + 3:i + 3 + size])
            i += 3 + size
            continue
        size = (0, 1, 2, 4)[prefix & 0x3]
        if i + 1 + size > len(data):
            raise DescriptorError(f"truncated item 0x{prefix:02x} at byte {i}: needs {size} data bytes")
        yield Item(i, _KINDS[(prefix >> 2) & 0x3], prefix >> 4, size, data[i + 1:i + 1 + size])
        i += 1 + size


@dataclass(frozen=True)
class ReportField:
    """report_count values of bit_size bits each, from one main item."""

    report_type: str
    report_id: int            # 0 when the descriptor has no report IDs
    bit_offset: int           # of the first value, counted after the report ID byte
    bit_size: int
    count: int
    flags: int
    usages: tuple             # variable: one per value (the last repeats); array: the selectable usages
    usage_range: tuple | None  # array fields given by a usage minimum / maximum: (first, last)
    logical_min: int
    logical_max: int
    physical_min: int
    physical_max: int
    unit: int
    unit_exponent: int
    application: int          # usage of the enclosing application collection (0: none)
    collection: tuple         # usages of the enclosing collections, outermost first

    @property
    def constant(self) -> bool:
        return bool(self.flags & 0x01)

    @property
    def variable(self) -> bool:
        return bool(self.flags & 0x02)

    @property
    def relative(self) -> bool:
        return bool(self.flags & 0x04)

    @property
    def null_state(self) -> bool:
        return bool(self.flags & 0x40)

    @property
    def signed(self) -> bool:
        return self.logical_min < 0

    def usage_at(self, index: int) -> int:
        if not self.usages:
            return 0
        return self.usages[index] if index < len(self.usages) else self.usages[-1]

    def array_usage(self, value: int) -> int:
        """The usage an array value selects (0: none)."""
        k = value - self.logical_min
        if k < 0 or value > self.logical_max:
            return 0
        if self.usage_range is not None:
            first, last = self.usage_range
            return first + k if first + k <= last else 0
        return self.usages[k] if k < len(self.usages) else 0

    def raw(self, bits: int, index: int) -> int:
        """The index-th value from the report's bits (an int of the data after the report ID)."""
        v = (bits >> (self.bit_offset + index * self.bit_size)) & ((1 << self.bit_size) - 1)
        if self.signed and self.bit_size > 0 and v & (1 << (self.bit_size - 1)):
            v -= 1 << self.bit_size
        return v

    def in_range(self, value: int) -> bool:
        return self.logical_min <= value <= self.logical_max


@dataclass
class _Globals:
    usage_page: int = 0
    logical_min: int = 0
    logical_max: int = 0
    physical_min: int = 0
    physical_max: int = 0
    unit_exponent: int = 0
    unit: int = 0
    report_size: int = 0
    report_id: int = 0
    report_count: int = 0

    def copy(self) -> "_Globals":
        return _Globals(**self.__dict__)


@dataclass
class ReportDescriptor:
    fields: list
    uses_report_ids: bool
    collections: list = field(default_factory=list)   # (collection type, usage) in order
    report_bits: dict = field(default_factory=dict)   # (type, id) -> bits after the ID byte

    def report_ids(self, report_type: str = INPUT) -> list:
        return sorted({rid for (t, rid) in self.report_bits if t == report_type})

    def report_length(self, report_type: str, report_id: int) -> int:
        """Bytes of a whole report, the report ID byte included when the device uses IDs."""
        bits = self.report_bits.get((report_type, report_id))
        if bits is None:
            raise KeyError(f"no {report_type} report {report_id}")
        return (bits + 7) // 8 + (1 if self.uses_report_ids else 0)

    def fields_of(self, report_type: str, report_id: int) -> list:
        return [f for f in self.fields if f.report_type == report_type and f.report_id == report_id]

    def decode(self, report: bytes, report_type: str = INPUT):
        """A DecodedReport of raw report bytes, or None when the report ID is unknown or the report
        is shorter than the descriptor says. Extra trailing bytes are allowed."""
        report = bytes(report)
        if not report:
            return None
        if self.uses_report_ids:
            rid, payload = report[0], report[1:]
        else:
            rid, payload = 0, report
        bits = self.report_bits.get((report_type, rid))
        if bits is None or len(payload) * 8 < bits:
            return None
        value = int.from_bytes(payload[:(bits + 7) // 8], "little")
        return DecodedReport(rid, [(f, [f.raw(value, i) for i in range(f.count)])
                                   for f in self.fields_of(report_type, rid)])


@dataclass
class DecodedReport:
    report_id: int
    values: list  # (ReportField, [raw values]) in report order

    def variables(self):
        """(usage, raw value, field) of every non-constant variable value."""
        for f, vals in self.values:
            if f.constant or not f.variable:
                continue
            for i, v in enumerate(vals):
                yield f.usage_at(i), v, f

    def value(self, target: int):
        """(raw value, field) of the first variable with this usage, or None."""
        for u, v, f in self.variables():
            if u == target:
                return v, f
        return None

    def active_usages(self) -> set:
        """Usages that are 'on': variables of 1-bit / boolean fields with a non-zero in-range value
        (buttons), and every usage an array field selects (button arrays, keyboards)."""
        out = set()
        for f, vals in self.values:
            if f.constant:
                continue
            if f.variable:
                for i, v in enumerate(vals):
                    if v and f.in_range(v) and f.logical_max - f.logical_min == 1:
                        out.add(f.usage_at(i))
            else:
                for v in vals:
                    u = f.array_usage(v)
                    if u:
                        out.add(u)
        return out

    def buttons(self) -> set:
        """Button page numbers (1 = Button 1) that are pressed."""
        return {u & 0xFFFF for u in self.active_usages() if u >> 16 == PAGE_BUTTON}


def hat_direction(value: int, f: ReportField):
    """A hat switch value to (dx, dy) with y up, or (0, 0) for the null state. Eight positions
    clockwise from up (45 degrees apart); four-position hats are 90 degrees apart."""
    if not f.in_range(value):
        return (0, 0)
    positions = f.logical_max - f.logical_min + 1
    k = value - f.logical_min
    if positions == 4:
        k *= 2
    elif positions != 8:
        return (0, 0)
    return ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))[k]


def parse_report_descriptor(descriptor: bytes) -> ReportDescriptor:
    """Every Input / Output / Feature field of a descriptor, with its place in its report."""
    g = _Globals()
    stack = []
    usages: list = []
    usage_min = usage_max = None
    collections: list = []      # stack of (type, usage)
    collection_log: list = []
    fields_out: list = []
    offsets: dict = {}          # (type, id) -> bits so far
    uses_ids = False

    def extended(item: Item) -> int:
        return item.unsigned if item.size == 4 else usage(g.usage_page, item.unsigned)

    for item in iter_items(descriptor):
        if item.kind == "global":
            t = item.tag
            if t == 0x0:
                g.usage_page = item.unsigned
            elif t == 0x1:
                g.logical_min = item.signed
            elif t == 0x2:
                g.logical_max = item.signed if g.logical_min < 0 else item.unsigned
            elif t == 0x3:
                g.physical_min = item.signed
            elif t == 0x4:
                g.physical_max = item.signed if g.physical_min < 0 else item.unsigned
            elif t == 0x5:
                g.unit_exponent = item.signed
            elif t == 0x6:
                g.unit = item.unsigned
            elif t == 0x7:
                g.report_size = item.unsigned
                if g.report_size > 32:
                    raise DescriptorError(f"report size {g.report_size} at byte {item.offset}: more than 32 bits")
            elif t == 0x8:
                g.report_id = item.unsigned
                if not 1 <= g.report_id <= 255:
                    raise DescriptorError(f"report ID {g.report_id} at byte {item.offset}: must be 1..255")
                uses_ids = True
            elif t == 0x9:
                g.report_count = item.unsigned
            elif t == 0xA:
                if len(stack) >= MAX_DEPTH:
                    raise DescriptorError(f"push at byte {item.offset}: stack deeper than {MAX_DEPTH}")
                stack.append(g.copy())
            elif t == 0xB:
                if not stack:
                    raise DescriptorError(f"pop at byte {item.offset} without a push")
                g = stack.pop()
        elif item.kind == "local":
            t = item.tag
            if t == 0x0:
                if len(usages) < MAX_USAGES_PER_ITEM:
                    usages.append(extended(item))
            elif t == 0x1:
                usage_min = extended(item)
            elif t == 0x2:
                usage_max = extended(item)
                if usage_min is not None:
                    if usage_max < usage_min:
                        raise DescriptorError(f"usage maximum below minimum at byte {item.offset}")
                    last = min(usage_max, usage_min + MAX_USAGES_PER_ITEM - 1 - len(usages))
                    usages.extend(range(usage_min, last + 1))
            # designators, strings, delimiters: not needed
        elif item.kind == "main":
            t = item.tag
            if t in _MAIN_TAGS:
                rtype = _MAIN_TAGS[t]
                key = (rtype, g.report_id)
                start = offsets.get(key, 0)
                count, size = g.report_count, g.report_size
                if start + count * size > MAX_REPORT_BITS:
                    raise DescriptorError(f"{rtype} report {g.report_id} grows beyond {MAX_REPORT_BITS // 8} "
                                          f"bytes at byte {item.offset}")
                flags = item.unsigned
                array_range = None
                if not flags & 0x02 and usage_min is not None and usage_max is not None and usage_max >= usage_min:
                    array_range = (usage_min, usage_max)
                app = next((u for (ct, u) in collections if ct == 1), 0)
                if count and size:
                    fields_out.append(ReportField(
                        rtype, g.report_id, start, size, count, flags, tuple(usages), array_range,
                        g.logical_min, g.logical_max, g.physical_min, g.physical_max, g.unit,
                        g.unit_exponent, app, tuple(u for (_, u) in collections)))
                offsets[key] = start + count * size
            elif t == 0xA:  # collection
                if len(collections) >= MAX_DEPTH:
                    raise DescriptorError(f"collections nested deeper than {MAX_DEPTH} at byte {item.offset}")
                entry = (item.unsigned, usages[0] if usages else 0)
                collections.append(entry)
                collection_log.append(entry)
            elif t == 0xC:  # end collection
                if not collections:
                    raise DescriptorError(f"end collection at byte {item.offset} without a collection")
                collections.pop()
            usages, usage_min, usage_max = [], None, None
    return ReportDescriptor(fields_out, uses_ids, collection_log, offsets)


def descriptor_from_hex(text: str) -> bytes:
    """Bytes from hex text; '#' starts a comment to the end of the line."""
    return bytes.fromhex("".join(line.split("#", 1)[0] for line in text.splitlines()))


__all__ = ["DescriptorError", "Item", "ReportField", "ReportDescriptor", "DecodedReport", "iter_items",
           "parse_report_descriptor", "hat_direction", "usage", "descriptor_from_hex", "INPUT", "OUTPUT",
           "FEATURE", "USAGE_NAMES", "GAMEPAD_APPLICATIONS"]
