"""Gamepads through hidapi: enumerate, open, read without blocking, assign pads to characters.

`GamepadManager` is polled from the main thread (a Blender modal timer): each `poll()` reads every
open pad until its queue is empty, keeps the last valid report, and returns one `GamepadState`
per character slot. Nothing in it raises: a pad that is unplugged (hidapi raises OSError /
IOError from read, or the pad disappears from hid.enumerate()) gives its slot the neutral state
and a status message, and its slot waits for it: the same pad (same serial number, else same
path) plugged in again gets the same slot back. Garbage reports (wrong length, unknown report ID,
bad CRC, random bytes) are dropped by the parsers and the last valid state stays.

hidapi comes in two Python flavours, both handled: the Cython `hidapi` package
(`hid.device()`, `open_path`, `set_nonblocking`, `read(n)` -> list of ints; this project's
hidapi 0.15.0) and the ctypes `hid` package (`hid.Device(path=...)`, `nonblocking = True`,
`read(n)` -> bytes).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from ..core.control_mapping import GamepadState
from . import pads
from .calibration import DeadZones, PadCalibrator
from .hid_descriptor import GAMEPAD_APPLICATIONS
from .switch_pro import SwitchProHandshake

log = logging.getLogger(__name__)

READ_SIZE = 1024           # larger than any gamepad report (DS4 Bluetooth 0x19: 547 bytes)
MAX_READS_PER_POLL = 256   # a pad at 1 kHz queues ~33 reports per 30 Hz frame
IO_ERRORS = (OSError, IOError, ValueError, RuntimeError)

_USAGE_PAGE_GD = 0x01
_GAMEPAD_USAGES = {u & 0xFFFF for u in GAMEPAD_APPLICATIONS}


def _text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return str(value)


def device_key(info: dict) -> str:
    """What identifies a pad across reconnects: its serial number (a Bluetooth pad's MAC), else
    its path (the same USB port)."""
    serial = _text(info.get("serial_number")).strip()
    vid, pid = info.get("vendor_id", 0), info.get("product_id", 0)
    if serial and serial.strip("0") not in ("", "1"):  # a USB Switch Pro says "000000000001"
        return f"{vid:04x}:{pid:04x}:{serial}"
    return f"{vid:04x}:{pid:04x}@{_text(info.get('path'))}"


def _gamepad_collection(info: dict) -> bool:
    return info.get("usage_page") == _USAGE_PAGE_GD and info.get("usage") in _GAMEPAD_USAGES


def looks_like_gamepad(info: dict) -> bool:
    """A Game Pad / Joystick / Multi-axis top-level collection, or a known pad whose platform
    gives no usage (older hidapi on Linux says 0 / 0). hidapi lists a device once per top-level
    collection on some platforms: a known pad's keyboard or consumer collection is not a pad."""
    if _gamepad_collection(info):
        return True
    vid, pid = info.get("vendor_id", 0), info.get("product_id", 0)
    known = (vid, pid) in KNOWN_PADS or (vid == pads.MICROSOFT_VID and pid in pads.XBOX_BT_PIDS)
    return known and not info.get("usage_page")


KNOWN_PADS = {(pads.SONY_VID, p) for p in pads.DS4_PIDS | pads.DUALSENSE_PIDS} | {
    (pads.NINTENDO_VID, pads.SWITCH_PRO_PID)}


class DeviceHandle:
    """One open hidapi device behind a small uniform interface (bytes in, bytes out)."""

    def __init__(self, hid_module, info: dict):
        path = info.get("path")
        if hasattr(hid_module, "device"):          # Cython hidapi (pip install hidapi)
            dev = hid_module.device()
            dev.open_path(path)
            dev.set_nonblocking(1)
            self._cython = True
        elif hasattr(hid_module, "Device"):        # ctypes hid (pip install hid)
            dev = hid_module.Device(path=path)
            dev.nonblocking = True
            self._cython = False
        else:
            raise OSError("the hid module offers neither device() nor Device")
        self.dev = dev

    def read(self, size: int = READ_SIZE) -> bytes:
        data = self.dev.read(size) if self._cython else self.dev.read(size, 0)
        return bytes(data or b"")

    def write(self, data: bytes) -> int:
        return self.dev.write(bytes(data))

    def feature_report(self, report_id: int, size: int) -> bytes:
        return bytes(self.dev.get_feature_report(report_id, size))

    def report_descriptor(self):
        getter = getattr(self.dev, "get_report_descriptor", None)
        if getter is None:
            return None
        try:
            return bytes(getter())
        except IO_ERRORS:
            return None

    def close(self) -> None:
        try:
            self.dev.close()
        except IO_ERRORS:
            pass


@dataclass
class Pad:
    """A pad the manager knows: open or waiting to reconnect."""

    key: str
    name: str
    info: dict
    slot: int | None
    handle: DeviceHandle | None = None
    parser: object = None
    calibrator: PadCalibrator = field(default_factory=PadCalibrator)
    state: GamepadState = field(default_factory=lambda: GamepadState.neutral(connected=False))
    handshake: SwitchProHandshake | None = None
    reports: int = 0
    ignored: int = 0

    @property
    def connected(self) -> bool:
        return self.handle is not None


class GamepadManager:
    """Pads -> character slots. poll() every frame; states(), state(slot), status for the UI.

    hid_module   the hidapi module (default: `import hid`); a test double works the same
    slots        how many characters can take a pad
    on_status    called with every status message (connect, disconnect, errors)
    """

    def __init__(self, hid_module=None, slots: int = 4, dead_zones: DeadZones | None = None,
                 on_status=None, rescan_interval: float = 1.0, clock=time.monotonic):
        self.slots = max(1, int(slots))
        self.dead_zones = dead_zones or DeadZones()
        self.on_status = on_status
        self.rescan_interval = rescan_interval
        self.clock = clock
        self.pads: dict = {}            # key -> Pad (open ones and ones waiting to reconnect)
        self.assignment: dict = {}      # key -> slot, kept across disconnects
        self.messages: list = []
        self._last_scan = None
        self.hid = hid_module
        if self.hid is None:
            try:
                import hid  # noqa: PLC0415 - optional at import time
                self.hid = hid
            except ImportError as exc:
                self.hid = None
                self._status(f"Gamepads unavailable: the hidapi module is not installed ({exc}); "
                             "the keyboard still works")

    # status -----------------------------------------------------------------------------------
    def _status(self, message: str) -> None:
        self.messages.append(message)
        del self.messages[:-50]
        log.info("%s", message)
        if self.on_status is not None:
            try:
                self.on_status(message)
            except Exception:  # a UI callback must not break input  # noqa: BLE001
                log.exception("gamepad status callback failed")

    @property
    def status(self) -> str:
        return self.messages[-1] if self.messages else ""

    def _label(self, pad: Pad) -> str:
        who = f"player {pad.slot + 1}" if pad.slot is not None else "unassigned"
        return f"{pad.name} ({who})"

    # slots ------------------------------------------------------------------------------------
    def _free_slot(self):
        taken = set(self.assignment.values())
        return next((s for s in range(self.slots) if s not in taken), None)

    def assign(self, key: str, slot: int) -> None:
        """Give a pad (by key) a slot; a pad holding that slot swaps with it."""
        if not 0 <= slot < self.slots:
            raise ValueError(f"slot {slot} outside 0..{self.slots - 1}")
        old = self.assignment.get(key)
        other = next((k for k, s in self.assignment.items() if s == slot and k != key), None)
        if other is not None:
            if old is None:
                del self.assignment[other]
            else:
                self.assignment[other] = old
            if other in self.pads:
                self.pads[other].slot = self.assignment.get(other)
        self.assignment[key] = slot
        if key in self.pads:
            self.pads[key].slot = slot

    def release(self, slot: int) -> None:
        """Free a slot (its pad becomes unassigned; a disconnected one is forgotten)."""
        for key, s in list(self.assignment.items()):
            if s == slot:
                del self.assignment[key]
                pad = self.pads.get(key)
                if pad is not None:
                    pad.slot = None
                    if not pad.connected:
                        del self.pads[key]

    # devices ----------------------------------------------------------------------------------
    def _enumerate(self):
        if self.hid is None:
            return None
        try:
            return list(self.hid.enumerate())
        except IO_ERRORS as exc:
            self._status(f"Cannot list HID devices: {exc}")
            return None

    def scan(self) -> None:
        """Open new pads, notice removed ones. poll() calls it every rescan_interval seconds."""
        self._last_scan = self.clock()
        infos = self._enumerate()
        if infos is None:
            return
        present = {}
        for info in infos:
            if isinstance(info, dict) and looks_like_gamepad(info):
                key = device_key(info)
                if key not in present or (_gamepad_collection(info) and not _gamepad_collection(present[key])):
                    present[key] = info
        for key, pad in list(self.pads.items()):
            if pad.connected and key not in present:
                self._disconnect(pad, "was unplugged")
        for key, info in present.items():
            pad = self.pads.get(key)
            if pad is None or not pad.connected:
                self._open(key, info)

    def _open(self, key: str, info: dict) -> None:
        try:
            handle = DeviceHandle(self.hid, info)
        except IO_ERRORS as exc:
            pad = self.pads.get(key)
            if pad is None or pad.info.get("_open_error") != str(exc):
                self._status(f"Cannot open {_text(info.get('product_string')) or key}: {exc} "
                             "(on Linux the user needs read/write access to /dev/hidraw*)")
            info = dict(info, _open_error=str(exc))
            if pad is not None:
                pad.info = info
            return
        descriptor = handle.report_descriptor()
        parser = pads.identify_parser(info.get("vendor_id", 0), info.get("product_id", 0), descriptor)
        if parser is None:
            handle.close()
            return
        known = self.pads.get(key)
        reconnect = known is not None
        if key not in self.assignment:
            slot = self._free_slot()
            if slot is not None:
                self.assignment[key] = slot
        slot = self.assignment.get(key)
        name = _text(info.get("product_string")) or parser.name
        pad = Pad(key=key, name=f"{parser.name}" if parser.name != "HID gamepad" else name, info=info,
                  slot=slot, handle=handle, parser=parser,
                  calibrator=PadCalibrator(dead_zones=self.dead_zones),
                  state=GamepadState.neutral())
        self.pads[key] = pad
        self._start(pad)
        verb = "reconnected" if reconnect else "connected"
        extra = "" if slot is not None else f": all {self.slots} slots are taken"
        self._status(f"{self._label(pad)} {verb}{extra}")

    def _start(self, pad: Pad) -> None:
        """Per-pad start-up writes: Sony Bluetooth full reports, the Switch Pro handshake."""
        if isinstance(pad.parser, (pads.DualShock4Parser, pads.DualSenseParser)):
            # Reading the calibration feature report (0x05 over Bluetooth) makes a Sony pad send its
            # full report (0x11 / 0x31) instead of the reduced 0x01; over USB it is harmless.
            try:
                pad.handle.feature_report(0x05, 41)
            except IO_ERRORS:
                pass
        elif isinstance(pad.parser, pads.SwitchProParser):
            pad.handshake = SwitchProHandshake(player=pad.slot or 0)
            self._write(pad, pad.handshake.start(self.clock()))

    def _write(self, pad: Pad, packets) -> None:
        for packet in packets:
            try:
                pad.handle.write(packet)
            except IO_ERRORS as exc:
                self._disconnect(pad, f"stopped answering ({exc})")
                return

    def _disconnect(self, pad: Pad, why: str) -> None:
        if pad.handle is not None:
            pad.handle.close()
        pad.handle = None
        pad.handshake = None
        pad.state = GamepadState.neutral(connected=False)
        self._status(f"{self._label(pad)} {why}: its character gets neutral input until it is "
                     "plugged back in")

    def _read(self, pad: Pad) -> None:
        latest = None
        for _ in range(MAX_READS_PER_POLL):
            try:
                report = pad.handle.read(READ_SIZE)
            except IO_ERRORS as exc:
                self._disconnect(pad, f"was disconnected ({exc})")
                return
            if not report:
                break
            pad.reports += 1
            if pad.handshake is not None:
                self._write(pad, pad.handshake.on_report(report, self.clock()))
                if pad.handle is None:
                    return
            try:
                reading = pad.parser.parse(report)
            except Exception:  # a parser bug must not take the session down  # noqa: BLE001
                log.exception("gamepad report parser failed on %r", report[:16])
                reading = None
            if reading is None:
                pad.ignored += 1
                continue
            latest = reading
        if pad.handshake is not None and pad.handle is not None:
            self._write(pad, pad.handshake.poll(self.clock()))
            if pad.handshake is not None and pad.handshake.done:
                if not pad.handshake.full_mode:
                    self._status(f"{self._label(pad)} did not switch to full reports; "
                                 "using its simple report")
                pad.handshake = None
        if latest is not None and pad.handle is not None:
            pad.state = pad.calibrator.process(latest)

    def poll(self) -> list:
        """Read every pad; the state per slot (neutral for an empty or unplugged slot)."""
        now = self.clock()
        if self.hid is not None and (self._last_scan is None or now - self._last_scan >= self.rescan_interval):
            self.scan()
        for pad in list(self.pads.values()):
            if pad.connected:
                self._read(pad)
        return self.states()

    def states(self) -> list:
        out = [GamepadState.neutral(connected=False) for _ in range(self.slots)]
        for pad in self.pads.values():
            if pad.slot is not None and pad.slot < self.slots:
                out[pad.slot] = pad.state if pad.connected else GamepadState.neutral(connected=False)
        return out

    def state(self, slot: int) -> GamepadState:
        if 0 <= slot < self.slots:
            return self.states()[slot]
        return GamepadState.neutral(connected=False)

    def recalibrate(self, slot: int | None = None) -> None:
        """Forget learned calibration (all pads or one slot's); relearned from the next readings."""
        for pad in self.pads.values():
            if slot is None or pad.slot == slot:
                pad.calibrator.reset()

    def describe(self) -> list:
        """(slot, name, connected, key) for the UI, sorted by slot."""
        rows = [(p.slot, p.name, p.connected, p.key) for p in self.pads.values()]
        return sorted(rows, key=lambda r: (r[0] is None, r[0] if r[0] is not None else 0, r[3]))

    def close(self) -> None:
        for pad in self.pads.values():
            if pad.handle is not None:
                pad.handle.close()
                pad.handle = None
        self.pads.clear()


__all__ = ["GamepadManager", "DeviceHandle", "Pad", "device_key", "looks_like_gamepad", "KNOWN_PADS"]
