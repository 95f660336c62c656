"""Nintendo Switch Pro Controller: the writes that switch it to its full input report 0x30.

Plugged in or paired, the pad sends the simple report 0x3F (Bluetooth; on change only) or
nothing useful (USB) until the host talks to it. Over USB the host first sends the pad's own
USB commands (output report 0x80: 0x02 handshake, 0x03 3 Mbit/s UART, 0x02 again, 0x04 "talk USB
HID only, no timeout"), each but the last answered by report 0x81 with the same command byte;
the sequence is the Linux hid-nintendo driver's (nintendo_hid_probe: baud rate, handshake, no
timeout after an initial handshake) and dekuNukem's USB-HID-Notes.md. Then, over USB and
Bluetooth alike, subcommands go in output report 0x01 =
[0x01, counter 0..15, 8 rumble bytes, subcommand, arguments] (dekuNukem,
bluetooth_hid_notes.md "OUTPUT 0x01"), answered by input report 0x21 whose byte 13 has bit 0x80
set (ACK) and byte 14 repeats the subcommand. Subcommand 0x03 with argument 0x30 selects the
standard full mode (report 0x30 at 60 / 120 Hz); 0x30 sets the player lights.

Neutral rumble data is 00 01 40 40 00 01 40 40 (dekuNukem, "Rumble data"). The functions build
the exact bytes; `SwitchProHandshake` is the small state machine a pad connection runs, fed with
the pad's reports and a clock, so the whole exchange can be tested without a pad.
"""
from __future__ import annotations

NINTENDO_VID = 0x057E
SWITCH_PRO_PID = 0x2009

OUTPUT_SUBCOMMAND = 0x01
OUTPUT_USB_COMMAND = 0x80
INPUT_USB_REPLY = 0x81
INPUT_SUBCOMMAND_REPLY = 0x21
INPUT_FULL = 0x30
INPUT_SIMPLE = 0x3F

USB_HANDSHAKE = 0x02
USB_BAUD_3M = 0x03
USB_NO_TIMEOUT = 0x04

SUBCMD_SET_INPUT_REPORT_MODE = 0x03
SUBCMD_SET_PLAYER_LIGHTS = 0x30
SUBCMD_ENABLE_IMU = 0x40
SUBCMD_ENABLE_VIBRATION = 0x48

MODE_FULL = 0x30
MODE_SIMPLE = 0x3F

NEUTRAL_RUMBLE = bytes([0x00, 0x01, 0x40, 0x40, 0x00, 0x01, 0x40, 0x40])


def usb_command(command: int) -> bytes:
    """Output report 0x80 with one USB command byte."""
    return bytes([OUTPUT_USB_COMMAND, command & 0xFF])


USB_INIT_SEQUENCE = (usb_command(USB_HANDSHAKE), usb_command(USB_BAUD_3M),
                     usb_command(USB_HANDSHAKE), usb_command(USB_NO_TIMEOUT))


def subcommand(counter: int, command: int, args: bytes = b"", rumble: bytes = NEUTRAL_RUMBLE,
               pad_to: int | None = None) -> bytes:
    """Output report 0x01: [0x01, counter & 0xF, rumble (8), command, args], zero padded."""
    rumble = bytes(rumble)
    if len(rumble) != 8:
        raise ValueError("rumble data is 8 bytes")
    out = bytes([OUTPUT_SUBCOMMAND, counter & 0x0F]) + rumble + bytes([command & 0xFF]) + bytes(args)
    if pad_to is not None and len(out) < pad_to:
        out += bytes(pad_to - len(out))
    return out


def set_input_report_mode(counter: int, mode: int = MODE_FULL, **kwargs) -> bytes:
    return subcommand(counter, SUBCMD_SET_INPUT_REPORT_MODE, bytes([mode]), **kwargs)


def set_player_lights(counter: int, player: int, **kwargs) -> bytes:
    """Lights 1..4 show the player (slot 0 -> first light); players past 4 flash."""
    bits = 1 << (player % 4)
    if player >= 4:
        bits <<= 4  # flashing instead of steady
    return subcommand(counter, SUBCMD_SET_PLAYER_LIGHTS, bytes([bits]), **kwargs)


def is_subcommand_ack(report: bytes, command: int) -> bool:
    report = bytes(report)
    return (len(report) >= 15 and report[0] == INPUT_SUBCOMMAND_REPLY and bool(report[13] & 0x80)
            and report[14] == command)


class SwitchProHandshake:
    """Drives a Pro Controller into report mode 0x30.

    start(now), on_report(report, now) and poll(now) return the output reports to write now.
    transport becomes "usb" when the pad answers the USB handshake and "bluetooth" when it does
    not (or when it already streams 0x3F / 0x21 / 0x30 reports); done is set once report mode
    0x30 is confirmed or the retries run out (the simple report 0x3F is parsed meanwhile).
    """

    REPLY_TIMEOUT = 0.25
    MODE_TIMEOUT = 0.5
    MODE_RETRIES = 3

    def __init__(self, player: int = 0):
        self.player = player
        self.state = "idle"
        self.transport = None
        self.done = False
        self.full_mode = False
        self.counter = 0
        self._deadline = 0.0
        self._retries = 0
        self.sent: list = []  # everything written, in order (for status and tests)

    def _next_counter(self) -> int:
        c = self.counter
        self.counter = (self.counter + 1) & 0x0F
        return c

    def _emit(self, packets) -> list:
        self.sent.extend(packets)
        return list(packets)

    def _go(self, state: str, now: float, timeout: float, packets) -> list:
        self.state = state
        self._deadline = now + timeout
        return self._emit(packets)

    def _request_mode(self, now: float) -> list:
        return self._go("mode", now, self.MODE_TIMEOUT, [set_input_report_mode(self._next_counter(), MODE_FULL)])

    def _request_lights(self, now: float) -> list:
        return self._go("lights", now, self.MODE_TIMEOUT,
                        [set_player_lights(self._next_counter(), self.player)])

    def _finish(self) -> list:
        self.state = "done"
        self.done = True
        return []

    def start(self, now: float) -> list:
        return self._go("probe", now, self.REPLY_TIMEOUT, [usb_command(USB_HANDSHAKE)])

    def on_report(self, report: bytes, now: float) -> list:
        report = bytes(report)
        if not report or self.done:
            return []
        rid = report[0]
        if self.state == "probe":
            if rid == INPUT_USB_REPLY and len(report) >= 2 and report[1] == USB_HANDSHAKE:
                self.transport = "usb"
                return self._go("baud", now, self.REPLY_TIMEOUT, [usb_command(USB_BAUD_3M)])
            if rid in (INPUT_SIMPLE, INPUT_SUBCOMMAND_REPLY, INPUT_FULL):
                self.transport = "bluetooth"
                return self._request_mode(now)
        elif self.state == "baud":
            if rid == INPUT_USB_REPLY and len(report) >= 2 and report[1] == USB_BAUD_3M:
                return self._go("handshake2", now, self.REPLY_TIMEOUT, [usb_command(USB_HANDSHAKE)])
        elif self.state == "handshake2":
            if rid == INPUT_USB_REPLY and len(report) >= 2 and report[1] == USB_HANDSHAKE:
                out = self._emit([usb_command(USB_NO_TIMEOUT)])
                return out + self._request_mode(now)
        elif self.state == "mode":
            if rid == INPUT_FULL or is_subcommand_ack(report, SUBCMD_SET_INPUT_REPORT_MODE):
                self.full_mode = True
                return self._request_lights(now)
        elif self.state == "lights":
            if is_subcommand_ack(report, SUBCMD_SET_PLAYER_LIGHTS):
                return self._finish()
        return []

    def poll(self, now: float) -> list:
        if self.done or self.state == "idle" or now < self._deadline:
            return []
        if self.state == "probe":  # no USB answer: Bluetooth
            self.transport = "bluetooth"
            return self._request_mode(now)
        if self.state == "baud":
            return self._go("handshake2", now, self.REPLY_TIMEOUT, [usb_command(USB_HANDSHAKE)])
        if self.state == "handshake2":
            return self._emit([usb_command(USB_NO_TIMEOUT)]) + self._request_mode(now)
        if self.state == "mode":
            self._retries += 1
            if self._retries > self.MODE_RETRIES:
                return self._finish()
            return self._request_mode(now)
        if self.state == "lights":
            return self._finish()
        return []


__all__ = ["NEUTRAL_RUMBLE", "USB_INIT_SEQUENCE", "usb_command", "subcommand", "set_input_report_mode",
           "set_player_lights", "is_subcommand_ack", "SwitchProHandshake", "MODE_FULL", "MODE_SIMPLE",
           "NINTENDO_VID", "SWITCH_PRO_PID"]
