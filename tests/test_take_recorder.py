"""TakeRecorder: step results frame by frame -> the validated Take, checked against arrays built by
hand (rest offsets for the joints the controller does not move, sign-continuous rotations, clipped
contacts and labels, a shared ball recorded once); and the controller's own frames through it."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from addon.core.errors import CourtsideError
from addon.core.skeleton import Skeleton
from addon.core.take import TakeRecorder

SKELETON = Skeleton(names=("Hips", "Spine", "Head"), parents=np.array([-1, 0, 1]),
                    offsets=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.2], [0.0, 0.0, 0.3]]))
FRAMES = 12


def _results(seed=0):
    """FRAMES made-up step results, with every other frame's rotations negated (same rotations)."""
    rng = np.random.default_rng(seed)
    xyzw = Rotation.random(FRAMES * 3, random_state=seed).as_quat().reshape(FRAMES, 3, 4)
    wxyz = xyzw[..., [3, 0, 1, 2]]
    out = []
    for f in range(FRAMES):
        sign = -1.0 if f % 2 else 1.0
        out.append(SimpleNamespace(rotations=sign * wxyz[f], root_translation=rng.normal(size=3),
                                   ball=rng.normal(size=3), contacts=rng.uniform(-0.5, 1.5, 5),
                                   phases=rng.normal(size=(5, 2)), actions=rng.uniform(-0.5, 1.5, 5)))
    return out, wxyz


def test_the_take_is_the_recorded_frames():
    results, wxyz = _results()
    recorder = TakeRecorder()
    for r in results:
        recorder.append(r)
    assert len(recorder) == FRAMES
    take = recorder.take("rec", SKELETON, 30)
    assert (take.name, take.fps, take.frames) == ("rec", 30.0, FRAMES)
    # Rotations: the same rotations as recorded, without sign flips between frames.
    assert np.allclose(np.abs((take.rotations * wxyz).sum(-1)), 1.0, atol=1e-12)
    assert ((take.rotations[1:] * take.rotations[:-1]).sum(-1) >= 0).all()
    assert np.array_equal(take.rotations[0], wxyz[0])
    expected = np.repeat(SKELETON.offsets[None], FRAMES, axis=0)
    expected[:, 0] = [r.root_translation for r in results]
    assert np.array_equal(take.translations, expected)
    assert np.array_equal(take.ball, [r.ball for r in results])
    assert np.array_equal(take.contacts, np.clip([r.contacts for r in results], 0, 1))
    assert np.array_equal(take.labels, np.clip([r.actions for r in results], 0, 1))
    assert np.array_equal(take.phases, [r.phases for r in results])


def test_a_recorded_frame_is_a_copy():
    results, _ = _results()
    recorder = TakeRecorder()
    recorder.append(results[0])
    kept = results[0].root_translation.copy()
    results[0].root_translation[:] = 99.0  # the controller reuses its arrays between steps
    assert np.array_equal(recorder.take("rec", SKELETON, 30).translations[0, 0], kept)


def test_a_shared_ball_is_recorded_once():
    results, _ = _results()
    other = TakeRecorder(records_ball=False)
    for r in results:
        other.append(r)
    assert np.isnan(other.take("second", SKELETON, 30).ball).all()


def test_an_empty_recording_is_a_named_error():
    with pytest.raises(CourtsideError, match="'nothing yet'.*empty"):
        TakeRecorder().take("nothing yet", SKELETON, 30)


def test_synthesis_records_the_controller_frames():
    """synthesize's Take holds exactly the frames a Controller stepped by hand gives."""
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.presets import shipped_folder
    from addon.core.synthesis import synthesize
    from addon.core.runtime.controller import Controller
    bundle = load_bundle(shipped_folder("models") / "default.npz")
    curves = load_control_preset("showcase")
    s = synthesize(bundle, curves, 1.0)
    controller = Controller(bundle, characters=1, positions=[[0.0, 0.0, 0.0]])
    values = curves.frames(30, 1.0)
    frames = [controller.step(1.0 / 30, values[f])[0] for f in range(s.take.frames)]
    assert np.array_equal(s.take.translations[:, 0], [r.root_translation for r in frames])
    assert np.array_equal(np.abs(s.take.rotations), np.abs([r.rotations for r in frames]))
    assert np.array_equal(s.take.ball, [r.ball for r in frames])
    assert np.array_equal(s.take.phases, [r.phases for r in frames])
