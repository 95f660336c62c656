"""The run-time fixes of docs/evaluation.md ("Runtime fixes"): a free ball obeys physics and only a
hand within reach changes it, the ball stays out of the legs, styles keep control (the noise inside
the usable band, the commanded trajectory and the turn direction kept), and foot locks plant the
foot's sole on the floor. Analytic cases first, then the shipped default network on the presets."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from addon.core.bundle import load_bundle
from addon.core.control_curves import load_control_preset
from addon.core.evaluation.harness import control_measures, roles_for
from addon.core.evaluation.motion import ball_measures, motion_from_synthesis
from addon.core.features import FPS, FRAME_S
from addon.core.runtime.encode import CONTROL, PAST
from addon.core.library import load_clip
from addon.core.runtime import ball_physics
from addon.core.runtime.ball_physics import (dribble_release_speed, hand_grips, leg_capsules, out_of_capsule,
                                              push_out_of_legs)
from addon.core.runtime.controller import Controller, track_facing_lag
from addon.core.runtime.foot_ik import FootSoles, foot_soles, lock_feet
from addon.core.runtime.settings import ControllerSettings
from addon.core.runtime.state import CharacterState
from addon.core.runtime.vectors import wrap
from addon.core.styles import CONTROL_BAND, NOISE_BAND, Style, bound_control, bound_noise, get_style
from addon.core.synthesis import synthesize

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "presets" / "models" / "default.npz"


@pytest.fixture(scope="module")
def default(cmu):
    if not DEFAULT.is_file():
        pytest.skip("presets/models/default.npz is not there yet")
    return load_bundle(DEFAULT), load_clip(cmu / "06_02.bvh").skeleton


def synthesised(bundle, skeleton, preset: str, style=None, seconds=None):
    curves = load_control_preset(preset)
    length = curves.duration if seconds is None else seconds
    settings = ControllerSettings()
    syn = synthesize(bundle, curves, length, style or Style(name="none"), skeleton, settings)
    m = motion_from_synthesis(syn, roles_for(bundle, skeleton), settings.floor)
    return syn, m, {**ball_measures(m), **control_measures(m, curves.frames(FPS, length), settings)}


# -- a free ball obeys physics ---------------------------------------------------------------------------

def test_hand_grips_need_a_palm_within_reach_and_a_predicted_contact():
    s = ControllerSettings()
    ball = np.array([0.0, 0.0, 1.0])
    palms = np.array([[s.ball_radius + s.hand_hold_m * 0.5, 0.0, 1.0],  # touching
                      [s.ball_radius + s.hand_reach_m + 0.01, 0.0, 1.0]])  # out of reach
    assert hand_grips(s, palms, np.array([1.0, 1.0]), ball) == pytest.approx([1.0, 0.0])
    assert hand_grips(s, palms, np.array([0.0, 1.0]), ball) == pytest.approx([0.0, 0.0])  # no contact: no grip
    halfway = np.array([[s.ball_radius + 0.5 * (s.hand_hold_m + s.hand_reach_m), 0.0, 1.0]] * 2)
    assert hand_grips(s, halfway, np.array([1.0, 1.0]), ball) == pytest.approx([0.5, 0.5])


def test_dribble_release_speed_bounces_the_ball_back_to_the_hand():
    s = ControllerSettings()
    rest = s.floor + s.ball_radius
    for height, apex in ((0.6, 0.9), (0.9, 0.9), (0.5, 1.1)):
        v = dribble_release_speed(height, apex, s)
        impact = np.sqrt(v * v + 2 * s.gravity * (height - rest))
        assert rest + (s.restitution * impact) ** 2 / (2 * s.gravity) == pytest.approx(apex)


def test_a_ball_released_mid_air_with_no_hand_near_follows_a_parabola_and_bounces(default):
    bundle, skeleton = default
    s = ControllerSettings()
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=s)
    st = c.state
    start = st.root_pos[0] + np.array([0.0, 1.0, 1.6])  # a metre to the left, above the head
    v0 = np.array([0.3, 0.2, 1.0])
    st.ball_pos[0], st.ball_vel[0] = start, v0
    st.hand_weight[0] = 0.0
    z, vz, free_flight = [start[2]], [v0[2]], True
    for n in range(1, 40):
        r = c.step(FRAME_S)[0]
        gap = np.linalg.norm(c.palms()[0] - r.ball, axis=-1).min() - s.ball_radius
        assert gap > s.hand_reach_m  # no hand anywhere near: nothing but physics moves it
        z.append(r.ball[2])
        vz.append(c.state.ball_vel[0, 2])
        if free_flight and r.ball[2] > s.ball_radius + 0.3:
            # the discrete parabola: v -= g dt, then p += v dt, every frame from the release
            expected = start + n * FRAME_S * v0 - s.gravity * FRAME_S ** 2 * n * (n + 1) / 2 * np.array([0, 0, 1])
            np.testing.assert_allclose(r.ball, expected, atol=1e-9)
        elif vz[-1] > 0 > vz[-2]:  # the bounce: on the floor, going up at restitution x the impact speed
            free_flight = False
            impact = vz[-2] - s.gravity * FRAME_S
            assert vz[-1] == pytest.approx(-s.restitution * impact)
            assert z[-1] < s.ball_radius + abs(impact) * FRAME_S
            break
    assert not free_flight, "the ball never reached the floor"
    low = np.flatnonzero((np.diff(np.sign(np.diff(z))) > 0)) + 1  # low points of the height
    assert all(z[k] < s.ball_radius + 0.3 for k in low)  # no turn in mid-air


def test_only_a_gripping_palm_at_the_ball_touches_it():
    s = ControllerSettings(hand_hold_m=0.04, hand_ik_max_m=0.1)
    ball = np.array([0.0, 0.0, 1.0])

    def palms(gap_left, gap_right):
        return np.array([[s.ball_radius + gap_left, 0.0, 1.0], [-(s.ball_radius + gap_right), 0.0, 1.0]])

    both = np.array([1.0, 1.0])
    assert ball_physics._touching(s, palms(0.02, 0.5), both, ball) == pytest.approx(1.0)  # within hand_hold_m
    assert ball_physics._touching(s, palms(0.14, 0.5), both, ball) == pytest.approx(0.0)  # hold + the arm's reach
    assert ball_physics._touching(s, palms(0.09, 0.5), both, ball) == pytest.approx(0.5)  # halfway: smoothstep(0.5)
    assert ball_physics._touching(s, palms(0.02, 0.5), np.array([0.0, 1.0]), ball) == pytest.approx(0.0)  # no grip


def _carry_frame(palms, net_pos):
    """What `_carry` reads of one frame, for one character: its palms, its network's ball (known, at
    rest), facing +x, no legs, no neck."""
    from types import SimpleNamespace
    return SimpleNamespace(net=np.array([True]), net_pos=np.asarray(net_pos, dtype=float)[None].copy(),
                           net_vel=np.zeros((1, 3)), palms=np.asarray(palms)[None], facing=np.array([[1.0, 0.0]]),
                           legs=None, neck_z=None)


@pytest.mark.parametrize("gap", [0.3, 0.0])
def test_a_grip_whose_palm_is_out_of_the_arms_reach_leaves_the_ball_in_free_flight(default, gap):
    """A predicted hand contact 0.3 m from the ball (inside hand_reach_m, where the arm reaches for
    it) no longer pulls the ball: it flies on as a free ball this frame (the parabola's step exactly);
    a palm at the ball does move it."""
    bundle, skeleton = default
    s = ControllerSettings(hand_ik_max_m=0.1)
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=s)
    st = c.state
    start, v0 = np.array([0.3, -0.25, 0.6]), np.array([0.2, 0.0, 1.5])
    palms = np.array([[0.3, 0.5, 1.0], [0.3, -0.25, 0.6 + s.ball_radius + gap]])
    st.ball_pos[0], st.ball_vel[0], st.hand_weight[0], st.shot_clock[0] = start, v0, 1.0, -1.0
    st.contacts[0] = 0.0
    st.contacts[0, ball_physics.HAND_CONTACTS[1]] = 1.0
    assert ball_physics._carry(st, s, _carry_frame(palms, start), 0, 0, None)
    flight = start + (v0 - [0.0, 0.0, s.gravity * FRAME_S]) * FRAME_S
    if gap > 0.0:
        np.testing.assert_allclose(st.ball_pos[0], flight, atol=1e-12)
    else:  # held: brought onto the palm (its surface PALM_GAP_M under it), not where it would fly
        assert np.linalg.norm(st.ball_pos[0] - flight) > 0.01
        assert np.linalg.norm(st.ball_pos[0] - palms[1]) == pytest.approx(s.ball_radius + ball_physics.PALM_GAP_M,
                                                                          abs=0.02)


@pytest.mark.parametrize("physics", [True, False])
def test_a_held_ball_called_onto_the_floor_stays_under_the_palm(default, physics):
    """The network's ball-floor contact while a palm holds the ball at waist height: with physics the
    snap moves it at most hand_hold_m below the holding palm (further, it was dragged out of the hand
    and left lying on the floor); without physics the reference's snap puts it on the floor."""
    bundle, skeleton = default
    s = ControllerSettings(free_ball_physics=physics)
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=s)
    st = c.state
    palms = np.array([[0.3, 0.25, 1.0], [0.3, -0.25, 0.9]])
    held = palms[1] - [0.0, 0.0, s.ball_radius + ball_physics.PALM_GAP_M]
    st.ball_pos[0], st.ball_vel[0], st.hand_weight[0], st.shot_clock[0] = held, 0.0, 1.0, -1.0
    st.contacts[0] = 0.0
    st.contacts[0, ball_physics.HAND_CONTACTS[1]] = 1.0
    st.contacts[0, ball_physics.BALL_FLOOR_CONTACT] = 1.0  # the network calls the ball onto the floor
    assert ball_physics._carry(st, s, _carry_frame(palms, held), 0, 0, None)
    below = palms[1, 2] - st.ball_pos[0, 2]
    if physics:
        assert below <= s.ball_radius + ball_physics.PALM_GAP_M + s.hand_hold_m + 1e-9
        assert st.ball_pos[0, 2] > s.floor + s.ball_radius + 0.5
    else:
        assert st.ball_pos[0, 2] == pytest.approx(s.floor + s.ball_radius)


# -- the ball and the legs ---------------------------------------------------------------------------------

def test_a_ball_placed_inside_a_leg_capsule_is_pushed_out_and_its_velocity_reflected():
    a, b = np.array([[0.0, 0.0, 0.5]]), np.array([[0.0, 0.0, 0.1]])
    need = 0.2
    ball = np.array([[0.05, 0.0, 0.3]])  # 5 cm in front of the shin's axis
    vel = np.array([[-2.0, 0.5, -1.0]])  # moving into it
    out, v = out_of_capsule(ball, vel, a, b, need, 0.5, np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(out, [[need, 0.0, 0.3]])  # out along the nearest way, onto the surface
    np.testing.assert_allclose(v, [[1.0, 0.5, -1.0]])  # the normal part reflected at half its speed
    # On the axis itself: out of the front (the facing), square to the axis.
    out, _ = out_of_capsule(np.array([[0.0, 0.0, 0.3]]), np.zeros((1, 3)), a, b, need, 0.5, np.array([[0.0, 1.0]]))
    np.testing.assert_allclose(out, [[0.0, need, 0.3]], atol=1e-12)
    # Outside: untouched.
    far = np.array([[0.3, 0.0, 0.3]])
    out, v = out_of_capsule(far, vel, a, b, need, 0.5, np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(out, far)
    np.testing.assert_allclose(v, vel)


def test_a_controlled_ball_leaves_a_leg_sideways_keeping_its_height():
    """`level`: out of a sloped thigh sideways onto its surface (its height kept), where the nearest
    way out pressed it down; a way out that is mostly vertical (a ball on top of the capsule's end)
    stays the nearest way."""
    a, b = np.array([[0.0, 0.0, 0.9]]), np.array([[0.0, 0.3, 0.5]])  # a thigh sloping 37 degrees sideways
    need = 0.2
    ball = np.array([[0.0, 0.07, 0.64]])  # 10 cm below-inside its axis: square to it is (0, -0.8, -0.6)
    nearest, _ = out_of_capsule(ball, np.zeros((1, 3)), a, b, need, 0.0, np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(nearest, [[0.0, -0.01, 0.58]], atol=1e-12)  # 6 cm down
    out, v = out_of_capsule(ball, np.zeros((1, 3)), a, b, need, 0.0, np.array([[1.0, 0.0]]), level=np.array([True]))
    # Level: 0.1 m / 0.8 (the normal's level part) to the side, which is onto the surface exactly.
    np.testing.assert_allclose(out, [[0.0, 0.07 - 0.125, 0.64]], atol=1e-12)
    ab = b[0] - a[0]
    t = (out[0] - a[0]) @ ab / (ab @ ab)
    assert np.linalg.norm(out[0] - (a[0] + t * ab)) == pytest.approx(need, abs=1e-12)
    np.testing.assert_allclose(v, 0.0)
    # Straight above the capsule's top end: the way out is up, as before.
    top = np.array([[0.0, 0.0, 1.0]])
    up, _ = out_of_capsule(top, np.zeros((1, 3)), a, b, need, 0.0, np.array([[1.0, 0.0]]), level=np.array([True]))
    np.testing.assert_allclose(up, [[0.0, 0.0, 0.9 + need]])


def test_the_controller_pushes_the_ball_out_of_the_posed_legs(default):
    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]])
    c.step(FRAME_S)
    st, s = c.state, c.settings
    a, b, radii = leg_capsules(st, c.rig, s)
    for k in range(a.shape[1]):  # every thigh and shin
        st.ball_pos[0] = 0.5 * (a[0, k] + b[0, k])
        st.ball_vel[0] = 0.0
        push_out_of_legs(st, c.rig, s, False)
        gaps = ball_physics._capsule_gap(st.ball_pos[0][None], a[0], b[0]) - radii
        assert gaps.min() >= s.ball_radius - 1e-9


@pytest.mark.parametrize("controlled", [False, True])
def test_a_controlled_ball_slides_past_its_own_legs_and_a_loose_one_bounces_off(default, controlled):
    """A ball the character controls (a dribble) is pushed out of its legs with its flight kept; a
    loose ball loses its speed into a leg (`leg_restitution` 0)."""
    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]])
    c.step(FRAME_S)
    st, s = c.state, c.settings
    a, b, radii = leg_capsules(st, c.rig, s)
    shin = a.shape[1] - 1  # (the thighs first, then the shins)
    axis = (b[0, shin] - a[0, shin]) / np.linalg.norm(b[0, shin] - a[0, shin])
    mid = 0.5 * (a[0, shin] + b[0, shin])
    side = mid - 0.5 * (a[0, shin - 1] + b[0, shin - 1])  # away from the other shin
    side -= np.dot(side, axis) * axis
    side /= np.linalg.norm(side)
    st.ball_pos[0] = mid + side * 0.05  # 5 cm off the shin's axis, on its outer side
    into = -side * 2.0 + np.array([0.0, 0.0, -3.0])  # a push down and into the shin
    st.ball_vel[0] = into
    push_out_of_legs(st, c.rig, s, False, np.array([controlled]))
    gaps = ball_physics._capsule_gap(st.ball_pos[0][None], a[0], b[0]) - radii
    assert gaps.min() >= s.ball_radius - 1e-9
    if controlled:
        np.testing.assert_allclose(st.ball_vel[0], into)
    else:
        normal = st.ball_pos[0] - (a[0, shin] + np.dot(st.ball_pos[0] - a[0, shin], axis) * axis)
        assert np.dot(st.ball_vel[0], normal) == pytest.approx(0.0, abs=1e-9)  # the speed into the leg gone
        np.testing.assert_allclose(np.dot(st.ball_vel[0], axis), np.dot(into, axis))  # along it kept


def test_a_styled_showcase_turn_keeps_its_dribble(default):
    """The showcase's left turn with `lively` seed 4: the crouched dribble's pushes and bounces graze
    the network's legs, which knocked the ball away at 9 s (2.2 m/s from one leg hit, bounce tops
    22 cm from the hand, the shot never taken); the dribble now slides past them and is kept."""
    bundle, skeleton = default
    _, _, m = synthesised(bundle, skeleton, "showcase", get_style("lively").with_seed(4))
    assert m["apexes"] >= 10
    assert m["apex_gap_cm"] < 5.0
    assert m["midair_reversals"] == 0
    assert m["ball_in_leg_pct"] < 2.0


def _push_state(pivot_y: float):
    """One character walking along +x at 1 m/s whose right hand lets go of the ball in front of its
    right hip; the network's dribble pivot puts the ball's bounce `pivot_y` to the side (+: left)."""
    st = CharacterState.start(1, 4, 4, 5, 5)
    tau = np.arange(st.traj.shape[1]) - PAST
    st.traj[0, :, CONTROL.position] = np.stack([tau * FRAME_S, np.zeros_like(tau, dtype=float)], axis=-1)
    st.traj[0, :, CONTROL.direction] = [1.0, 0.0]
    st.traj[0, :, CONTROL.xy("pivot")] = [0.5, pivot_y]
    st.ball_pos[0], st.ball_vel[0] = [0.2, -0.22, 0.7], [0.0, 0.0, -0.5]
    st.dribble_top[0], st.dribble_spot[0] = 0.85, [0.2, -0.22]
    return st


def test_a_crossover_push_is_moved_clear_of_the_legs_on_its_own_side():
    s = ControllerSettings()
    need = s.ball_radius + ball_physics.DRIBBLE_LEG_MARGIN

    def legs(left, right):  # shin-and-knee-high capsules standing at (x, y) in the root's frame
        a = np.array([[[*left, 0.05], [*right, 0.05]]])
        return a, a + [0.0, 0.0, 0.45], np.full(2, 0.06)

    def clearance(st, capsules):
        a, b, radii = capsules
        path = ball_physics._flight(st.ball_pos[0], st.ball_vel[0], s, 15)
        moved = np.zeros((len(path), 1, 3))
        moved[:, 0, 0] = np.arange(len(path)) * FRAME_S  # the legs carried along the trajectory
        gaps = ball_physics._capsule_gap(path[:, None], a[0][None] + moved, b[0][None] + moved) - radii
        return gaps[ball_physics.DRIBBLE_CLEAR_FROM:].min()

    # The right hand crosses the ball over to the left while the right leg steps out ahead of it;
    # then a dribble on the right, the right leg stepping in ahead of it (out to the right as before).
    for pivot_y, capsules, side in ((0.5, legs((-0.15, 0.2), (0.3, -0.28)), 1.0),
                                    (-0.5, legs((-0.15, 0.05), (0.34, -0.1)), -1.0)):
        free, st = _push_state(pivot_y), _push_state(pivot_y)
        ball_physics.dribble_push(free, s, 0, 0, 1)  # aimed as the pivot says, legs ignored
        ball_physics.dribble_push(st, s, 0, 0, 1, capsules)
        assert clearance(free, capsules) < need <= clearance(st, capsules)
        # moved out further on the side the ball goes to (for the crossover: not back to the pushing
        # right hand's side, where the network's left hand would not find it)
        assert side * st.ball_vel[0, 1] > side * free.ball_vel[0, 1] + 0.1
        assert st.ball_vel[0, 0] == pytest.approx(free.ball_vel[0, 0])
        assert st.ball_vel[0, 2] == pytest.approx(free.ball_vel[0, 2])  # the bounce's height is the hand's


# -- styles keep control -------------------------------------------------------------------------------------

def test_style_noise_is_clipped_to_the_band():
    rng = np.random.default_rng(0)
    std = rng.uniform(0.1, 2.0, 110)
    for amplitude in (0.25, 0.5, 0.75, 1.0, 3.0):
        offset = bound_noise(amplitude * rng.standard_normal((4, 110)) * std, std)
        rms = np.sqrt(np.mean((offset / std) ** 2, axis=-1))
        assert (rms <= NOISE_BAND[1] + 1e-12).all()
        assert (np.abs(offset / std) <= 2.0 * NOISE_BAND[1] + 1e-12).all()
    small = 0.2 * std * np.sign(rng.standard_normal(110))  # inside the band: kept as it is
    np.testing.assert_allclose(bound_noise(small, std), small)
    big = 5.0 * std  # a whole-sale offset is scaled down keeping its direction
    np.testing.assert_allclose(bound_noise(big, std), NOISE_BAND[1] * std)


def test_bound_control_keeps_the_commanded_columns_within_the_band():
    change = np.array([[0.9, -0.9, 0.1, 5.0]])
    mask = np.array([True, True, True, False])
    np.testing.assert_allclose(bound_control(change, mask), [[CONTROL_BAND, -CONTROL_BAND, 0.1, 5.0]])


def test_the_controller_applies_only_the_bounded_change_of_the_noise(default, monkeypatch):
    """With a zero offset the style changes nothing (the autoencoder's reconstruction error never
    reaches the network); any amplitude's latent offset stays within the band."""
    bundle, skeleton = default
    offsets = []
    import addon.core.runtime.controller as controller_module
    real = controller_module.bound_noise

    def spy(eps, std):
        out = real(eps, std)
        offsets.append((np.asarray(out), np.asarray(std)))
        return out
    monkeypatch.setattr(controller_module, "bound_noise", spy)
    huge = Style(name="huge", seed=4, amplitude=3.0)
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], style=huge)
    for _ in range(5):
        c.step(FRAME_S, {"move_x": 0.5})
    for out, std in offsets:
        assert np.sqrt(np.mean((out / std) ** 2)) <= NOISE_BAND[1] + 1e-9
    zero = Style(name="zero", seed=4, amplitude=1e-12)  # noise on, but as good as none
    a = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], style=zero)
    b = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]])
    for _ in range(10):
        ra, rb = a.step(FRAME_S, {"move_x": 0.5})[0], b.step(FRAME_S, {"move_x": 0.5})[0]
    np.testing.assert_allclose(ra.positions, rb.positions, atol=1e-3)


def test_the_facing_lag_keeps_the_way_round():
    st = CharacterState.start(1, 3, 1, 5, 5)
    st.heading[:] = np.radians(200.0)  # commanded: 200 degrees to the left of where the root faces
    st.facing_lag[:] = np.radians(200.0)
    yaw = st.root_yaw.copy()
    st.root_yaw[:] = wrap(st.root_yaw + np.radians(5.0))  # the root turns 5 degrees left
    track_facing_lag(st, yaw)
    assert np.degrees(st.facing_lag[0]) == pytest.approx(195.0)  # still 195 to the left, not 165 to the right


@pytest.mark.parametrize("style", ["lively", "loose", "wild"])
def test_a_styled_turn_keeps_the_commanded_direction(default, style):
    bundle, skeleton = default
    _, _, measures = synthesised(bundle, skeleton, "turn", get_style(style))
    assert abs(measures["turn_error_deg"]) < 90.0, measures["turn_error_deg"]


# -- feet ------------------------------------------------------------------------------------------------------

def test_foot_soles_from_the_rest_pose(default):
    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]])
    soles = FootSoles(c.rig)
    assert foot_soles(c.rig) is foot_soles(c.rig)
    rest = np.zeros((len(skeleton.names), 3))
    for j, p in enumerate(skeleton.parents):
        rest[j] = skeleton.offsets[j] + (rest[p] if p >= 0 else 0.0)
    identity = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (1, len(skeleton.names), 4))
    points = soles.points(identity, rest[None])[0]  # (S, 3, 3): heel, ball, toe tip per leg
    for side, (_, _, ankle) in enumerate(c.rig.leg_chains):
        sole = points[side, :, 2].min()
        np.testing.assert_allclose(points[side, :2, 2], sole)  # heel and ball on the sole, flat
        np.testing.assert_allclose(points[side, 0, :2], rest[ankle, :2])  # the heel under the ankle


def test_a_foot_the_leg_cannot_reach_rolls_onto_its_ball(default):
    """`roll_heel`: hips 3 cm beyond the leg's reach behind a standing foot: the ankle turns about
    the ball (the toe joint) until it is exactly `limit` from the hip, the ball and toe tip stay
    where they are, the heel rises; beyond `max_heel_roll_deg` it turns that far and no farther."""
    from addon.core import quat
    from addon.core.runtime.foot_ik import roll_heel
    from addon.core.runtime.pose import foot_ends, positions

    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]])
    c.step(FRAME_S)
    rig, s = c.rig, c.settings
    g_rot, g_pos = c.state.g_rot.copy(), c.state.g_pos.copy()
    upper, _, end = rig.leg_chains.T
    tips = foot_ends(rig, g_rot, g_pos)[:, rig.leg_sides]
    ankle, ball = g_pos[:, end], g_pos[:, rig.leg_balls]
    assert (rig.leg_balls >= 0).all()
    reach = np.linalg.norm(ankle - g_pos[:, upper], axis=-1)
    limit = reach - 0.03  # the hips as they are, the leg 3 cm short
    rolled = g_rot.copy()
    goal = roll_heel(rig, s, rolled, g_pos, tips, ankle.copy(), g_pos[:, upper], limit, np.ones_like(limit, bool))
    np.testing.assert_allclose(np.linalg.norm(goal - g_pos[:, upper], axis=-1), limit, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(goal - ball, axis=-1), np.linalg.norm(ankle - ball, axis=-1), atol=1e-12)
    assert (goal[..., 2] > ankle[..., 2]).all()  # the heel side up
    # Posed from the rolled ankle rotations with the ankle on its goal, the ball and the toe tip stay.
    turned = positions(rig, rolled, g_pos[:, rig.root_joint])
    shift = goal - turned[:, end]
    ball_after = turned[:, rig.leg_balls] + shift
    np.testing.assert_allclose(ball_after, ball, atol=1e-9)
    tips_after = foot_ends(rig, rolled, turned)[:, rig.leg_sides] + shift
    np.testing.assert_allclose(tips_after, tips, atol=1e-9)
    # Far out of reach: the most it turns.
    far = np.full_like(limit, 0.3)
    capped = g_rot.copy()
    roll_heel(rig, s, capped, g_pos, tips, ankle.copy(), g_pos[:, upper], far, np.ones_like(limit, bool))
    turn = quat.multiply(capped[:, end], quat.conjugate(g_rot[:, end]))
    angle = np.degrees(2 * np.arccos(np.clip(np.abs(turn[..., 0]), 0, 1)))
    np.testing.assert_allclose(angle, s.max_heel_roll_deg, atol=1e-6)


@pytest.mark.parametrize("hip_drop", [0.0, 0.06])
def test_a_planted_foot_lowest_point_is_on_its_floor(default, hip_drop):
    """Fully planted, the foot's lowest sole point is on the floor, unless the leg is stretched to
    `max_leg_extension` (the network stands the hips too high for that foot: then it is as low as
    the leg reaches, never higher than the network has it unless the network's is under the floor);
    never below the floor. Letting the hips
    down (`max_hip_drop_m`) plants the feet on average less than half as high as the network has
    them. The IK does not feed back into the network, so a run without it is the same motion."""
    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]],
                   settings=ControllerSettings(max_hip_drop_m=hip_drop))
    raw = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=ControllerSettings(foot_ik=False))
    soles, on_floor, planted, own = foot_soles(c.rig), 0, [], []
    upper, _, ankle = c.rig.leg_chains.T
    for f in range(240):  # (8 s: the steps of a lock the body leaves plant nothing, so the walk is long)
        controls = {"move_x": 0.7 if f > 20 else 0.0}
        c.step(FRAME_S, controls)
        raw.step(FRAME_S, controls)
        st = c.state
        lowest = soles.lowest(st.g_rot, st.g_pos)[0]
        assert (lowest >= c.settings.floor - 1e-6).all()  # never below the floor
        reach = np.linalg.norm(st.g_pos[0, ankle] - st.g_pos[0, upper], axis=-1)
        stretched = reach > c.settings.max_leg_extension * c.rig.leg_lengths - 1e-4
        full = (st.lock_weight[0] >= 1.0) & (st.plant_weight[0] >= 1.0)
        np.testing.assert_allclose(lowest[full & ~stretched], c.settings.floor, atol=1e-4)
        on_floor += int((full & ~stretched).sum())
        network = soles.lowest(raw.state.g_rot, raw.state.g_pos)[0]
        # never lifted above the network's foot, unless that is under the floor (then onto it)
        assert (lowest[full & ~stretched] <= np.maximum(network, c.settings.floor)[full & ~stretched] + 1e-6).all()
        planted.append(lowest[full])
        own.append(network[full])
    planted, own = np.concatenate(planted), np.concatenate(own)
    assert on_floor >= 10 and len(planted) > 100
    assert planted.mean() < (0.5 if hip_drop else 0.9) * own.mean()


# -- the forward dribble and the crossover still read as basketball ---------------------------------------------

@pytest.mark.parametrize("preset, gap_cm", [("dribble_forward", 2.0), ("crossover", 4.0)])
def test_the_hand_meets_the_ball_at_the_top_of_each_bounce(default, preset, gap_cm):
    """Without a style the physical ball still comes back to the hand at every bounce: closer than
    the network's own ball did (3.5 and 5.0 cm at the tops before the fixes), no turn in mid-air,
    not through the legs."""
    bundle, skeleton = default
    _, _, m = synthesised(bundle, skeleton, preset)
    assert m["apexes"] >= 6
    assert m["apex_gap_cm"] < gap_cm
    assert m["midair_reversals"] == 0
    assert m["ball_in_leg_pct"] < 2.0


def _turn_with_and_without_ik(bundle, skeleton, monkeypatch, seconds=6.0, settings=None):
    """The shipped turn preset's first `seconds`, with foot IK and without: per frame the state's
    locks, the feet, and the network's toes the IK was given (recorded by wrapping the real
    `lock_feet`; the runs drift apart by a few cm as the ball meets the IK'd legs)."""
    from addon.core.runtime import pose

    given = []

    def recording(st, rig, s, g_rot, g_pos, toes):
        given.append(toes[0, rig.leg_sides].copy())
        return lock_feet(st, rig, s, g_rot, g_pos, toes)

    values = load_control_preset("turn").frames(FPS, seconds)
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=settings)
    raw = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=ControllerSettings(foot_ik=False))
    monkeypatch.setattr(pose, "lock_feet", recording)
    soles, rows = foot_soles(c.rig), []
    for v in values:
        feet = c.step(FRAME_S, v)[0].feet
        raw_feet = raw.step(FRAME_S, v)[0].feet
        st = c.state
        stepping = (st.contacts[0, c.rig.leg_sides] > c.settings.contact_threshold) & ~st.locked[0]
        rows.append(dict(feet=feet, raw=raw_feet, toes=given[-1], locked=st.locked[0].copy(), stepping=stepping,
                         w=st.lock_weight[0].copy(), lock=st.lock_pos[0].copy(), pivot=st.pivot_weight[0],
                         lowest=soles.lowest(st.g_rot, st.g_pos)[0]))
    return c, {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_a_lock_the_body_leaves_steps_and_a_released_foot_swings_above_the_floor(default, monkeypatch):
    """The turn (a lunging, crouched dribble whose network keeps a contact on while its toe slides):
    a lock never follows the network's toe along the floor; once the toe is lock_max_offset_m
    away the foot steps (lets go, swings after it, locks again under it), and every release lifts the
    foot's lowest sole point on an arc above the floor (4 peak u (1 - u), u the release's progress) while
    it travels, so a locked toe stands still and a released one is in the air. Before, the lock moved
    in 45 % of its 230 locked frames (sliding with the toe) and releases dragged the foot along the
    floor at up to 7 m/s: skating (each foot's own floor) 0.88 m/s, 3.3x the network's own without
    locks (0.27); now 0.19."""
    from addon.core.evaluation import metrics
    bundle, skeleton = default
    c, r = _turn_with_and_without_ik(bundle, skeleton, monkeypatch)
    s = c.settings
    held = r["locked"][1:] & r["locked"][:-1] & (r["pivot"][1:, None] == 0)
    moved = np.linalg.norm(np.diff(r["lock"][..., :2], axis=0), axis=-1)
    assert held.sum() > 100
    # a lock moves only where the leg cannot hold it (over-extension), never with the toe: rare
    print(f"locked frames {held.sum()}, the lock moved in {(moved[held] > 1e-6).mean():.1%}; releases {(~r['locked'] & (r['w'] > 0)).sum()}")
    assert (moved[held] > 1e-6).mean() < 0.1
    assert r["stepping"].any()  # the turn does step (a contact on, the foot not locked)
    releasing = ~r["locked"] & (r["w"] > 0) & (r["w"] < 1)
    u = 1.0 - r["w"]
    far = np.linalg.norm(r["lock"][..., :2] - r["toes"][..., :2], axis=-1)
    peak = np.clip(s.release_lift_per_m * far, s.release_lift_min_m, s.release_lift_max_m)
    arc = 4 * peak * u * (1 - u)
    assert releasing.sum() > 20
    below = s.floor + arc[releasing] - r["lowest"][releasing]
    print(f"release frames: {releasing.sum()}, the foot at most {1000 * below.max():.2f} mm under its arc")
    assert below.max() < 1e-4
    # a short step lifts the foot as mocap's do: mid-way, the sole at least release_lift_min_m up
    mid = releasing & (np.abs(u - 0.5) < 0.1) & (far < 0.2)
    assert mid.any() and (r["lowest"][mid] - s.floor).min() >= 0.96 * s.release_lift_min_m
    heights = r["feet"][..., 2] - s.floor
    own = metrics.skating(r["feet"], heights, FPS)
    network = metrics.skating(r["raw"], r["raw"][..., 2] - s.floor, FPS)
    print(f"turn skating (each foot's own floor): {own:.3f} m/s with the locks, the network's own {network:.3f}")
    assert own < 0.8 * network


def test_a_foot_swept_over_the_floor_unlocked_clears_it(default, monkeypatch):
    """The turn's network sweeps unlocked toes over the floor at 1.4-4.7 m/s within 2 cm of it (79 %
    of the turn's skating, docs/evaluation.md "Session 13"). A swinging foot clears the floor: an
    unlocked foot end moving faster than swing_speed_m_s[1] has its lowest sole point at least
    swing_clearance_m up (ramped in from swing_speed_m_s[0]), and the turn's skating halves."""
    from addon.core.evaluation import metrics

    bundle, skeleton = default
    c, r = _turn_with_and_without_ik(bundle, skeleton, monkeypatch)
    s = c.settings
    assert (r["w"] >= 0.0).all() and (r["w"] <= 1.0).all()  # (a step's weight went to -0.17)
    free = (r["w"][1:] <= 0.0) & (r["w"][:-1] <= 0.0) & ~r["locked"][1:]
    speed = np.linalg.norm(np.diff(r["toes"][..., :2], axis=0), axis=-1) * FPS
    swept = free & (speed >= s.swing_speed_m_s[1])
    assert swept.sum() >= 10
    assert (r["lowest"][1:][swept] >= s.floor + s.swing_clearance_m - 1e-4).all()
    heights = r["feet"][..., 2] - s.floor
    _, flat = _turn_with_and_without_ik(bundle, skeleton, monkeypatch,
                                        settings=ControllerSettings(swing_clearance_m=0.0))
    scraping = metrics.skating(flat["feet"], flat["feet"][..., 2] - s.floor, FPS)
    assert metrics.skating(r["feet"], heights, FPS) < 0.6 * scraping
