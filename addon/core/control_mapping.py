"""From a gamepad or the keyboard to the controller's control values (pure Python, no hidapi).

The control scheme of the Local Motion Phases paper (section 8, `reference/lmp.md` section 9):

    left stick tilt      move in that direction without turning
    left stick roll      the angular change of the tilted stick's direction turns the facing
    left stick press     sprint
    triggers             spin: a quick facing rotation, trajectory unchanged (left / right)
    right stick          interaction vector I: where the ball is dribbled around the body
    right stick pressed  + moved: dribble height (vertical) and frequency (horizontal)
    buttons              hold / catch, shoot, steal

`GamepadState` is what `addon.devices` produces from any pad (normalised, dead zones and
calibration applied); `map_gamepad` and `map_keyboard` turn a state or a set of pressed keys into
`Controls`. Both are pure functions: what they need to remember between frames (the previous stick
direction, the turn not yet applied, the latched dribble height / frequency) goes in and comes out
as a `MappingMemory`. `GamepadMapper` / `KeyboardMapper` hold that memory for callers that prefer
an object.

Frames and signs (the conventions of `core.control_curves`, which keys the same channels):
the character's heading frame is x forward, y left, and positive rotation is counter-clockwise
seen from above (a left turn), as for a right-handed Z-up world. Stick coordinates in a
`GamepadState` are x right, y up (away from the player).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from .features import FRAME_S
from .runtime.channels import NEUTRAL

# A turn value of 1 turns the heading at this rate (rad/s); `Controls.turn_delta` is the turn of
# one step in radians. A full roll of the stick turns the heading by a full circle, spread over
# as many steps as this rate needs.
TURN_RATE_MAX = 2.0 * math.pi

BUTTON_NAMES = (
    "south", "east", "west", "north",            # positional face buttons (A B X Y on Xbox)
    "left_shoulder", "right_shoulder",           # L1 / R1, LB / RB, L / R
    "left_trigger", "right_trigger",             # the triggers' digital state (L2 / R2, ZL / ZR)
    "select", "start", "home", "capture", "touchpad", "mute",
    "left_stick", "right_stick",                 # stick presses (also in *_stick_pressed)
    "dpad_up", "dpad_down", "dpad_left", "dpad_right",
)


@dataclass(frozen=True)
class GamepadState:
    """One pad's normalised state.

    left_stick, right_stick  (x, y), x right, y up, inside the unit circle; radial dead zone
                             and calibration already applied (0, 0 at rest)
    left_trigger, ...        0 (released) .. 1 (fully pressed)
    buttons                  names from BUTTON_NAMES that are held
    dpad                     (x, y) in {-1, 0, 1}, y up
    connected                False for the neutral state of an unplugged pad
    """

    left_stick: tuple = (0.0, 0.0)
    right_stick: tuple = (0.0, 0.0)
    left_trigger: float = 0.0
    right_trigger: float = 0.0
    left_stick_pressed: bool = False
    right_stick_pressed: bool = False
    buttons: frozenset = frozenset()
    dpad: tuple = (0, 0)
    connected: bool = True

    @classmethod
    def neutral(cls, connected: bool = True) -> "GamepadState":
        return cls(connected=connected)

    def pressed(self, name: str) -> bool:
        if name == "left_stick":
            return self.left_stick_pressed
        if name == "right_stick":
            return self.right_stick_pressed
        return name in self.buttons

    @property
    def is_neutral(self) -> bool:
        return (self.left_stick == (0.0, 0.0) and self.right_stick == (0.0, 0.0)
                and self.left_trigger == 0.0 and self.right_trigger == 0.0
                and not self.left_stick_pressed and not self.right_stick_pressed
                and not self.buttons and self.dpad == (0, 0))


@dataclass(frozen=True)
class Controls:
    """The control values the motion controller consumes, one set per character per step.

    move_x, move_y        -1..1  travel direction and speed in the heading frame (x forward,
                                 y left); |move| <= 1; moving does not turn the character
    turn                  -1..1  heading turn rate as a fraction of TURN_RATE_MAX (positive =
                                 left, counter-clockwise from above)
    turn_delta            rad    the turn of this step, as the mappers give it (a stick roll is
                                 applied in full, spread at up to TURN_RATE_MAX); None (the
                                 default) lets the consumer integrate turn * TURN_RATE_MAX * dt
    sprint                 0..1  speeds the travel up towards the sprint speed
    spin                  -1..1  a quick facing rotation, trajectory unchanged (positive = left)
    dribble_x, dribble_y  -1..1  interaction vector I in the heading frame: where the ball is
                                 dribbled around the body (x front / behind, y left / right);
                                 0, 0 = the network's own choice
    dribble_height         0..1  0 = lowest, 0.5 = typical, 1 = highest bounce
    dribble_frequency      0..1  0 = slowest, 0.5 = typical, 1 = fastest
    hold, shoot, steal     0..1  buttons (hold also catches a pass)

    The names and ranges are those of `core.runtime.channels.CHANNELS` (plus turn_delta), so a
    keyed performance and a live pad drive the controller the same way.
    """

    move_x: float = 0.0
    move_y: float = 0.0
    turn: float = 0.0
    turn_delta: float | None = None
    sprint: float = 0.0
    spin: float = 0.0
    dribble_x: float = 0.0
    dribble_y: float = 0.0
    dribble_height: float = NEUTRAL["dribble_height"]
    dribble_frequency: float = NEUTRAL["dribble_frequency"]
    hold: float = 0.0
    shoot: float = 0.0
    steal: float = 0.0

    @classmethod
    def neutral(cls) -> "Controls":
        return cls()

    @property
    def move(self) -> tuple:
        return (self.move_x, self.move_y)

    @property
    def interaction(self) -> tuple:
        return (self.dribble_x, self.dribble_y)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, values: dict, dt: float = FRAME_S) -> "Controls":
        """From a dict of channel values (e.g. `ControlCurves.sample`); unknown keys are ignored,
        missing ones neutral; turn_delta follows from turn when it is not given."""
        known = {f.name for f in fields(cls)}
        kwargs = {k: float(v) for k, v in values.items() if k in known and v is not None}
        if "turn_delta" not in kwargs:
            kwargs["turn_delta"] = kwargs.get("turn", 0.0) * TURN_RATE_MAX * dt
        return cls(**kwargs)


@dataclass(frozen=True)
class MappingConfig:
    """How a pad maps to controls. Angles in radians, rates per second."""

    hold_button: str = "south"
    shoot_button: str = "west"
    steal_button: str = "east"
    # Rolling: the stick must be tilted at least this far (after the dead zone) in both samples
    # for their angular difference to count; steps smaller than roll_deadband are stick noise
    # and steps larger than roll_max_step are flicks through the centre, not rolls.
    roll_min_tilt: float = 0.5
    roll_deadband: float = 0.01
    roll_max_step: float = 2.5
    turn_rate_max: float = TURN_RATE_MAX
    # Dribble height / frequency change at this rate (full range per second) while the right
    # stick is pressed and pushed.
    dribble_rate: float = 1.0
    # Keyboard: turn fraction for Q / E, move magnitude for WASD without Shift.
    key_turn: float = 0.5
    key_move: float = 1.0


@dataclass(frozen=True)
class MappingMemory:
    """What mapping remembers from one step to the next."""

    stick_angle: float | None = None     # left stick direction at the previous step (rad)
    pending_turn: float = 0.0            # rolled but not yet applied (rad)
    dribble_height: float = NEUTRAL["dribble_height"]
    dribble_frequency: float = NEUTRAL["dribble_frequency"]
    interaction: tuple = (0.0, 0.0)      # last interaction vector (held while the stick is pressed)


def wrap_angle(a: float) -> float:
    """a mapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _rotate(x: float, y: float, angle: float) -> tuple:
    c, s = math.cos(angle), math.sin(angle)
    return (c * x - s * y, s * x + c * y)


def _limit_unit(x: float, y: float) -> tuple:
    m = math.hypot(x, y)
    return (x / m, y / m) if m > 1.0 else (x, y)


def _emit_turn(pending: float, dt: float, config: MappingConfig) -> tuple:
    """Apply as much of the pending turn as the rate allows this step: (turn, delta, rest)."""
    if dt <= 0.0:
        return 0.0, 0.0, pending
    step_max = config.turn_rate_max * dt
    delta = _clamp(pending, -step_max, step_max)
    return delta / step_max, delta, pending - delta


def stick_roll(previous_angle, x: float, y: float, config: MappingConfig = MappingConfig()) -> tuple:
    """(angle change in rad, current angle or None) of a stick at (x, y) since previous_angle.

    The change counts only while the stick is tilted at least roll_min_tilt, is larger than
    the noise deadband and smaller than a flick through the centre."""
    if math.hypot(x, y) < config.roll_min_tilt:
        return 0.0, None
    angle = math.atan2(y, x)
    if previous_angle is None:
        return 0.0, angle
    step = wrap_angle(angle - previous_angle)
    if abs(step) > config.roll_max_step:
        return 0.0, angle
    if abs(step) < config.roll_deadband:
        return 0.0, previous_angle  # keep the reference so slow rolls still add up
    return step, angle


def _stick_to_heading(x: float, y: float, relative_yaw: float) -> tuple:
    """Stick (x right, y up) to heading frame (x forward, y left), rotated by relative_yaw."""
    return _rotate(y, -x, relative_yaw)


def _latch_dribble(memory: MappingMemory, dx: float, dy: float, dt: float, config: MappingConfig) -> tuple:
    rate = config.dribble_rate * max(dt, 0.0)
    height = _clamp(memory.dribble_height + dy * rate, 0.0, 1.0)
    frequency = _clamp(memory.dribble_frequency + dx * rate, 0.0, 1.0)
    return height, frequency


def map_gamepad(state: GamepadState, memory: MappingMemory | None = None, dt: float = FRAME_S,
                config: MappingConfig = MappingConfig(), relative_yaw: float = 0.0) -> tuple:
    """(Controls, MappingMemory) for one step of dt seconds.

    relative_yaw is the angle (rad, counter-clockwise) from the character's heading to the
    direction "stick up" means, e.g. camera yaw minus character yaw for camera-relative control;
    0 makes the stick character-relative (up = forward).
    """
    memory = memory or MappingMemory()
    if not state.connected:
        # An unplugged pad: neutral controls, but the latched dribble settings survive.
        neutral = Controls(dribble_height=memory.dribble_height,
                           dribble_frequency=memory.dribble_frequency)
        return neutral, replace(memory, stick_angle=None, pending_turn=0.0, interaction=(0.0, 0.0))

    lx, ly = _limit_unit(*map(float, state.left_stick))
    rx, ry = _limit_unit(*map(float, state.right_stick))

    move_x, move_y = _stick_to_heading(lx, ly, relative_yaw)
    roll, angle = stick_roll(memory.stick_angle, lx, ly, config)
    turn, turn_delta, pending = _emit_turn(memory.pending_turn + roll, dt, config)

    if state.right_stick_pressed:
        height, frequency = _latch_dribble(memory, rx, ry, dt, config)
        interaction = memory.interaction
    else:
        height, frequency = memory.dribble_height, memory.dribble_frequency
        interaction = (ry, -rx)  # heading frame: stick up = in front, stick left = on the left

    controls = Controls(
        move_x=move_x, move_y=move_y,
        turn=turn, turn_delta=turn_delta,
        sprint=1.0 if state.left_stick_pressed else 0.0,
        spin=_clamp(float(state.left_trigger) - float(state.right_trigger), -1.0, 1.0),
        dribble_x=interaction[0], dribble_y=interaction[1],
        dribble_height=height, dribble_frequency=frequency,
        hold=1.0 if state.pressed(config.hold_button) else 0.0,
        shoot=1.0 if state.pressed(config.shoot_button) else 0.0,
        steal=1.0 if state.pressed(config.steal_button) else 0.0,
    )
    new_memory = MappingMemory(stick_angle=angle, pending_turn=pending, dribble_height=height,
                               dribble_frequency=frequency, interaction=interaction)
    return controls, new_memory


# Keyboard --------------------------------------------------------------------------------------

# Key names as Blender's event.type spells them, plus a few aliases; letters in any case.
KEY_ALIASES = {
    "LEFT_SHIFT": "SHIFT", "RIGHT_SHIFT": "SHIFT", "SHIFT_L": "SHIFT", "SHIFT_R": "SHIFT",
    "LEFT_CTRL": "CTRL", "RIGHT_CTRL": "CTRL", "CONTROL": "CTRL", "CONTROL_L": "CTRL", "CONTROL_R": "CTRL",
    "UP_ARROW": "UP", "DOWN_ARROW": "DOWN", "LEFT_ARROW": "LEFT", "RIGHT_ARROW": "RIGHT",
    "ARROWUP": "UP", "ARROWDOWN": "DOWN", "ARROWLEFT": "LEFT", "ARROWRIGHT": "RIGHT",
    " ": "SPACE", "SPACEBAR": "SPACE",
}

# The keyboard layout (documented in docs/gamepads.md):
KEYBOARD_LAYOUT = {
    "W": "move forward", "S": "move back", "A": "move left", "D": "move right",
    "Q": "turn left", "E": "turn right", "SHIFT": "sprint",
    "UP": "dribble in front", "DOWN": "dribble behind", "LEFT": "dribble left", "RIGHT": "dribble right",
    "CTRL + UP / DOWN": "dribble higher / lower", "CTRL + RIGHT / LEFT": "dribble faster / slower",
    "R": "spin left", "T": "spin right",
    "SPACE": "shoot", "H": "hold / catch", "F": "steal",
}


def normalise_keys(pressed) -> frozenset:
    out = set()
    for key in pressed:
        name = str(key).strip().upper() if str(key) != " " else " "
        out.add(KEY_ALIASES.get(name, name))
    return frozenset(out)


def map_keyboard(pressed, memory: MappingMemory | None = None, dt: float = FRAME_S,
                 config: MappingConfig = MappingConfig(), relative_yaw: float = 0.0) -> tuple:
    """(Controls, MappingMemory) from the set of held key names (see KEYBOARD_LAYOUT)."""
    memory = memory or MappingMemory()
    keys = normalise_keys(pressed)

    def axis(plus: str, minus: str) -> float:
        return float(plus in keys) - float(minus in keys)

    sx, sy = _limit_unit(axis("D", "A"), axis("W", "S"))
    move_x, move_y = _stick_to_heading(sx * config.key_move, sy * config.key_move, relative_yaw)

    turn_rate = axis("Q", "E") * config.key_turn  # Q = left = positive
    pending = memory.pending_turn + turn_rate * config.turn_rate_max * max(dt, 0.0)
    turn, turn_delta, pending = _emit_turn(pending, dt, config)

    ax, ay = _limit_unit(axis("RIGHT", "LEFT"), axis("UP", "DOWN"))
    if "CTRL" in keys:
        height, frequency = _latch_dribble(memory, ax, ay, dt, config)
        interaction = memory.interaction
    else:
        height, frequency = memory.dribble_height, memory.dribble_frequency
        interaction = (ay, -ax)

    controls = Controls(
        move_x=move_x, move_y=move_y, turn=turn, turn_delta=turn_delta,
        sprint=1.0 if "SHIFT" in keys else 0.0,
        spin=axis("R", "T"),
        dribble_x=interaction[0], dribble_y=interaction[1],
        dribble_height=height, dribble_frequency=frequency,
        hold=1.0 if "H" in keys else 0.0,
        shoot=1.0 if "SPACE" in keys else 0.0,
        steal=1.0 if "F" in keys else 0.0,
    )
    new_memory = MappingMemory(stick_angle=None, pending_turn=pending, dribble_height=height,
                               dribble_frequency=frequency, interaction=interaction)
    return controls, new_memory


@dataclass
class GamepadMapper:
    """map_gamepad with its memory kept inside, one per character."""

    config: MappingConfig = MappingConfig()
    memory: MappingMemory = field(default_factory=MappingMemory)

    def step(self, state: GamepadState, dt: float = FRAME_S, relative_yaw: float = 0.0) -> Controls:
        controls, self.memory = map_gamepad(state, self.memory, dt, self.config, relative_yaw)
        return controls


@dataclass
class KeyboardMapper:
    """map_keyboard with its memory kept inside."""

    config: MappingConfig = MappingConfig()
    memory: MappingMemory = field(default_factory=MappingMemory)

    def step(self, pressed, dt: float = FRAME_S, relative_yaw: float = 0.0) -> Controls:
        controls, self.memory = map_keyboard(pressed, self.memory, dt, self.config, relative_yaw)
        return controls


__all__ = ["TURN_RATE_MAX", "BUTTON_NAMES", "GamepadState", "Controls", "MappingConfig", "MappingMemory",
           "map_gamepad", "map_keyboard", "stick_roll", "wrap_angle", "normalise_keys", "KEYBOARD_LAYOUT",
           "GamepadMapper", "KeyboardMapper"]
