"""Training and loading networks from Blender: TrainingSession, the operators, the launcher.

Blender runs in this process (the bpy module); the trainer runs in a subprocess (this venv's
Python, which has torch) on a tiny library (06_02 and 06_06 copied into a temp folder) with a tiny
configuration (1-3 epochs, 2 experts, hidden 32, 1 control epoch, 1 thread). Modal timers never
run in background Blender, so the tests drive TrainingSession (start / poll / cancel / wait) and
the operators' execute() path, which waits for the same session.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.data import network as network_data, prefs  # noqa: E402
from addon.blender.jobs import launcher  # noqa: E402
from addon.blender.ops import train_ops  # noqa: E402
from addon.blender.ui import live_panel, network_panels  # noqa: E402
from addon.blender.jobs.training import (CANCELLED, FAILED, FINISHED, TrainingSession,  # noqa: E402
                                            checkpoint_info, error_line)
from addon.core.bundle import METADATA_KEY, array_json, load_bundle, save_bundle  # noqa: E402
from courtside import extension_build  # noqa: E402

from blender_fixtures import registered  # noqa: E402,F401

pytestmark = pytest.mark.blender

CLIPS = ("06_02.bvh", "06_06.bvh")
TINY = dict(epochs=1, control_epochs=1, experts=2, hidden=32, threads=1)
# Only a guard against a hung trainer, never a speed bound: a loaded machine is slow, not wrong.
HANG_S = 600


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    network_data.clear_cache()
    yield bpy.context.scene


@pytest.fixture(scope="module")
def library(tmp_path_factory, cmu) -> Path:
    """A folder with copies of the two clips (the tests never write next to ../shared)."""
    folder = tmp_path_factory.mktemp("library")
    for name in CLIPS:
        shutil.copy2(cmu / name, folder / name)
    return folder


def clip_files(library: Path) -> list[str]:
    return [str(library / name) for name in CLIPS]


def import_library(library: Path) -> None:
    assert bpy.ops.courtside.import_clips(files=[{"name": n} for n in CLIPS], directory=f"{library}/") == {'FINISHED'}


def tiny_settings(scene, **overrides) -> None:
    settings = scene.courtside.training
    for key, value in dict(TINY, **overrides).items():
        setattr(settings, key, value)


@pytest.fixture(scope="module")
def staged(tmp_path_factory) -> Path:
    """The extension folder as installed: the add-on package with training/ and presets/ inside."""
    stage = extension_build.stage_extension(stage_dir=tmp_path_factory.mktemp("extension") / "courtside")
    assert (stage / "training" / "__main__.py").is_file() and (stage / "blender" / "jobs" / "launcher.py").is_file()
    assert not list(stage.rglob("__pycache__"))
    return stage


@pytest.fixture(scope="module")
def staged_run(staged, library, tmp_path_factory):
    """A tiny run from the staged extension layout (the installed path), finished."""
    run = tmp_path_factory.mktemp("staged_run") / "run"
    session = TrainingSession(clip_files(library), run, addon_dir=staged, **TINY).start()
    assert session.command()[2] == str(staged / "blender" / "jobs" / "launcher.py")
    progress = session.wait(timeout=HANG_S)
    assert progress.state == FINISHED, (progress, list(session.stderr_tail))
    return session


# -- training --------------------------------------------------------------------------------------------

def test_train_operator_reports_progress_and_loads_the_bundle(library, tmp_path):
    import_library(library)
    scene = bpy.context.scene
    tiny_settings(scene)
    run = tmp_path / "run"
    assert bpy.ops.courtside.train_network(run_folder=str(run)) == {'FINISHED'}
    session = train_ops.last_session()
    assert session.run_dir == run and session.arguments()[-2:] != ["--resume"]
    assert {"--progress-json", "--threads", "1", "--hidden", "32,32"} <= set(session.arguments())
    # The trainer's JSON lines, parsed: the step count rises and the loss is a finite number.
    steps = [e for e in session.events if e["event"] == "step"]
    assert len(steps) >= 3
    numbers = [e["step"] for e in steps]
    assert numbers == sorted(numbers) and numbers[-1] > numbers[0]
    assert all(math.isfinite(e["loss"]) for e in steps)
    epochs = [e for e in session.events if e["event"] == "epoch"]
    assert [e["epoch"] for e in epochs] == [1, 2] and [e["model"] for e in epochs] == ["motion", "control"]
    done = [e for e in session.events if e["event"] == "done"]
    assert done and done[0]["bundle"] == str(run / "model.npz")
    # ... and copied into the progress properties.
    props = bpy.context.window_manager.courtside_training
    assert props.state == FINISHED and props.step == props.total_steps == done[0]["total_steps"] > 0
    assert props.epochs == 2 and math.isfinite(props.loss) and props.loss > 0 and props.error == ""
    # The bundle is the scene's network, named with what it is.
    network = scene.courtside.network
    assert network.filepath == str(run / "model.npz") and network.name == "model.npz"
    assert (network.experts, network.hidden, network.clips) == (2, "32 x 32", "06_02, 06_06")
    assert network.inputs > 0 and network.outputs > 0 and len(network.dataset_hash) == 40
    assert network.size_mb == pytest.approx((run / "model.npz").stat().st_size / 2 ** 20)
    assert network_data.is_in_memory(scene) and network_data.active_bundle(scene).experts == 2
    assert checkpoint_info(run) == {"epochs_done": 2, "epochs": 2}
    # A second run over the same folder needs Resume or Start Over.
    with pytest.raises(RuntimeError, match="already holds a checkpoint: resume it or start over"):
        bpy.ops.courtside.train_network(run_folder=str(run))


def test_the_installed_layout_trains_from_the_extension_folder(staged, staged_run):
    # The launcher registered the staged package as `addon` and imported its bundled training/.
    launched = next(line for line in staged_run.stderr_tail if line.startswith("courtside launcher:"))
    assert f"addon {staged}," in launched and f"training {staged / 'training'}," in launched
    bundle = load_bundle(staged_run.result())
    assert bundle.experts == 2 and bundle.has_control_model


def test_launcher_help_from_the_staged_extension(staged, tmp_path):
    done = subprocess.run(launcher.command(sys.executable, staged, ["--help"]), cwd=tmp_path,
                          capture_output=True, text=True, timeout=HANG_S)
    assert done.returncode == 0, done.stderr
    assert "usage: python -m training" in done.stdout and "--progress-json" in done.stdout


def test_cancel_keeps_the_last_checkpoint_and_resume_finishes(library, tmp_path):
    run = tmp_path / "run"
    # Enough epochs that the cancel, sent after the first epoch event is seen, always lands
    # before the end even when a loaded machine delays this loop (3 epochs once finished first).
    options = dict(TINY, epochs=12)
    session = TrainingSession(clip_files(library), run, **options).start()
    deadline = time.perf_counter() + HANG_S
    while session.running and not any(e["event"] == "epoch" for e in session.events):
        assert time.perf_counter() < deadline, list(session.stderr_tail)
        session.poll()
        time.sleep(0.02)
    session.cancel()
    progress = session.wait(timeout=HANG_S)
    assert progress.state == CANCELLED, (progress, list(session.stderr_tail))
    assert session.process.returncode is not None  # the trainer is gone
    assert progress.epochs_done >= 1 and session.result() is None
    assert (run / "checkpoint.pt").is_file() and not (run / "model.npz").exists()
    assert not list(run.glob(".*.tmp"))  # nothing half-written
    info = checkpoint_info(run)
    assert info["epochs"] == 13 and 1 <= info["epochs_done"] < 13

    resumed = TrainingSession(clip_files(library), run, resume=True, **options).start()
    progress = resumed.wait(timeout=HANG_S)
    assert progress.state == FINISHED, (progress, list(resumed.stderr_tail))
    start = next(e for e in resumed.events if e["event"] == "start")
    assert start["resumed"] is True and start["step"] > 0 and start["epoch"] == info["epochs_done"]
    assert progress.step == progress.total_steps == start["total_steps"]
    assert resumed.result() == run / "model.npz" and load_bundle(run / "model.npz").experts == 2


class _ModalOperator:
    """The train operator's modal methods on a plain object: background Blender runs no modal
    handlers, so the test sends the events itself (ESC, then timer ticks)."""

    modal = train_ops.COURTSIDE_OT_train_network.modal
    _end_modal = train_ops.COURTSIDE_OT_train_network._end_modal
    _finish = train_ops.COURTSIDE_OT_train_network._finish

    def __init__(self, session):
        self._session, self._timer, self.reports = session, None, []

    def report(self, kind, message):
        self.reports.append((sorted(kind)[0], message))


class _Event:
    def __init__(self, type, value='NOTHING'):
        self.type, self.value = type, value


@pytest.fixture(scope="module")
def six_clip_library(tmp_path_factory, cmu) -> Path:
    """Six clips: after the first is analysed, five more keep the trainer in its dataset phase
    for seconds, so an ESC sent then lands there even when a loaded machine delays this test."""
    folder = tmp_path_factory.mktemp("six_clips")
    for name in (*CLIPS, "06_03.bvh", "06_04.bvh", "06_05.bvh", "06_07.bvh"):
        shutil.copy2(cmu / name, folder / name)
    return folder


def test_esc_while_building_the_dataset_stops_and_leaves_nothing_half_written(six_clip_library, tmp_path):
    import_library(six_clip_library)
    run = tmp_path / "run"
    files = sorted(str(p) for p in six_clip_library.glob("*.bvh"))
    session = TrainingSession(files, run, **TINY).start()
    operator = _ModalOperator(session)
    deadline = time.perf_counter() + HANG_S

    def first_clip_analysed():
        return any(line.startswith(f"dataset: 1/{len(files)}") for line in session.stdout_tail)

    while operator.modal(bpy.context, _Event('TIMER')) == {'PASS_THROUGH'} and not first_clip_analysed():
        assert time.perf_counter() < deadline, list(session.stderr_tail)
        time.sleep(0.01)
    assert session.running and session.progress.phase == "dataset"
    assert operator.modal(bpy.context, _Event('MOUSEMOVE')) == {'PASS_THROUGH'}  # Blender stays usable
    assert operator.modal(bpy.context, _Event('ESC', 'PRESS')) == {'RUNNING_MODAL'}
    while (result := operator.modal(bpy.context, _Event('TIMER'))) == {'PASS_THROUGH'}:
        assert time.perf_counter() < deadline + HANG_S, list(session.stderr_tail)
        time.sleep(0.02)
    assert result == {'CANCELLED'} and session.progress.state == CANCELLED
    assert session.process.returncode is not None  # the trainer is gone
    assert operator.reports == [('WARNING', "Training cancelled before the first epoch ended; nothing was saved")]
    assert bpy.context.window_manager.courtside_training.state == CANCELLED
    assert not (run / "checkpoint.pt").exists() and not (run / "model.npz").exists()
    assert not list(run.glob(".*.tmp"))  # a dataset.npz, if written, is complete (atomic)
    assert checkpoint_info(run) is None
    assert not bpy.context.scene.courtside.network.filepath


def test_a_missing_trainer_python_names_the_preference(library, tmp_path, monkeypatch):
    import_library(library)
    monkeypatch.setattr(prefs.DEFAULTS, "trainer_python", "/no/such/python3")
    with pytest.raises(RuntimeError, match=r"Trainer Python '/no/such/python3' does not exist; set the "
                                           r"Courtside add-on preference 'Trainer Python'"):
        bpy.ops.courtside.train_network(run_folder=str(tmp_path / "run"))
    props = bpy.context.window_manager.courtside_training
    assert props.state == FAILED and "Trainer Python" in props.error and train_ops.active_session() is None


def test_a_python_without_torch_reports_the_launchers_message(library, tmp_path, monkeypatch):
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp_path / "bare")], check=True)
    bare = tmp_path / "bare" / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")
    import_library(library)
    tiny_settings(bpy.context.scene)
    monkeypatch.setattr(prefs.DEFAULTS, "trainer_python", str(bare))
    with pytest.raises(RuntimeError) as error:
        bpy.ops.courtside.train_network(run_folder=str(tmp_path / "run"))
    message = str(error.value)
    assert "cannot import" in message and "set the Courtside add-on preference 'Trainer Python'" in message
    assert "Traceback" not in message
    assert train_ops.last_session().progress.state == FAILED


def test_a_failing_trainer_reports_its_own_error(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    session = TrainingSession([empty], tmp_path / "run", **TINY).start()
    progress = session.wait(timeout=HANG_S)
    assert progress.state == FAILED
    assert progress.error == f"no mocap files in {empty}"  # the trainer's `error: ...` line
    with pytest.raises(Exception, match="no mocap files"):
        session.result()


def test_an_empty_clip_library_is_refused_before_starting():
    with pytest.raises(RuntimeError, match="the clip library is empty"):
        bpy.ops.courtside.train_network()
    assert train_ops.active_session() is None


def test_error_lines_and_run_folders():
    assert error_line(["x", "error: first", "noise", "error: the last one"]) == "the last one"
    assert error_line(["usage: ...", "python -m training: error: argument --epochs: invalid int value: 'x'"]) \
        == "argument --epochs: invalid int value: 'x'"
    assert error_line(["Traceback (most recent call last):", "ValueError: no"]) is None
    # From the source tree the add-on is no extension: runs go to the temp folder.
    assert prefs.runs_root(create=False).name == "courtside-runs"
    name = train_ops.run_name("My Scene/1", ["/a/x.bvh", "/a/y.bvh"])
    assert name.startswith("My_Scene_1-") and name == train_ops.run_name("My Scene/1", ["/a/y.bvh", "/a/x.bvh"])


# -- loading -----------------------------------------------------------------------------------------------

def _rewrite(source: Path, target: Path, change) -> Path:
    with np.load(source, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    meta = array_json(arrays.pop(METADATA_KEY))
    change(meta)
    for key in ("format", "format_version", "dtype"):
        meta.pop(key, None)
    save_bundle(target, arrays, meta)
    return target


def test_load_network_checks_the_skeleton_and_the_file(staged_run, library, tmp_path):
    import_library(library)  # the active clip's armature is the character
    scene = bpy.context.scene
    good = staged_run.result()
    assert bpy.ops.courtside.load_network(filepath=str(good)) == {'FINISHED'}
    network = scene.courtside.network
    assert network.filepath == str(good) and network.experts == 2 and network.clips == "06_02, 06_06"
    before = (network.filepath, network.name, network.experts, network.dataset_hash)

    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(good.read_bytes()[:5000])
    with pytest.raises(RuntimeError, match=r"corrupt\.npz: not a readable model bundle"):
        bpy.ops.courtside.load_network(filepath=str(corrupt))
    assert (network.filepath, network.name, network.experts, network.dataset_hash) == before

    def rename_bones(meta):
        meta["skeleton"]["names"] = [f"Other{name}" for name in meta["skeleton"]["names"]]

    other = _rewrite(good, tmp_path / "other.npz", rename_bones)
    with pytest.raises(RuntimeError, match=r"other\.npz: this network was trained for another skeleton"):
        bpy.ops.courtside.load_network(filepath=str(other))
    assert (network.filepath, network.name, network.experts, network.dataset_hash) == before
    with pytest.raises(RuntimeError, match="no such model bundle"):
        bpy.ops.courtside.load_network(filepath=str(tmp_path / "missing.npz"))
    assert network.filepath == str(good)


def test_the_network_survives_save_and_reload(staged_run, tmp_path):
    good = staged_run.result()
    assert bpy.ops.courtside.load_network(filepath=str(good)) == {'FINISHED'}
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    network_data.clear_cache()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    network = scene.courtside.network
    assert (network.filepath, network.name, network.experts) == (str(good), "model.npz", 2)
    assert not network_data.is_in_memory(scene)
    assert network_data.active_bundle(scene).experts == 2 and network_data.is_in_memory(scene)


def test_load_default_network(staged_run, tmp_path, monkeypatch):
    monkeypatch.setattr(network_data, "default_network_candidates", lambda: [tmp_path / "presets" / "default.npz"])
    with pytest.raises(RuntimeError, match="poll"):  # no default network installed: the button is off
        bpy.ops.courtside.load_default_network()
    (tmp_path / "presets").mkdir()
    shutil.copy2(staged_run.result(), tmp_path / "presets" / "default.npz")
    assert bpy.ops.courtside.load_default_network() == {'FINISHED'}
    network = bpy.context.scene.courtside.network
    assert network.is_default and network.name == "default.npz" and network.experts == 2


# -- the panel -----------------------------------------------------------------------------------------------

class _Layout:
    """Stands in for a UILayout (panels never draw in background Blender): records labels and buttons."""

    def __init__(self, record=None):
        self.record = record if record is not None else {"labels": [], "operators": [], "props": []}

    def __getattr__(self, name):  # row(), column(), box(), split() ... give a nested layout
        return lambda *args, **kwargs: _Layout(self.record)

    def __setattr__(self, name, value):
        if name == "record":
            object.__setattr__(self, name, value)

    def label(self, text="", **kwargs):
        self.record["labels"].append(text)

    def operator(self, idname, text="", **kwargs):
        self.record["operators"].append((idname, text))
        return _Layout(self.record)

    def prop(self, data, name, **kwargs):
        assert hasattr(data, name), name
        self.record["props"].append(name)

    def progress(self, factor=0.0, type='BAR', text=""):
        self.record["labels"].append(f"[progress {factor:.2f}] {text}")


def draw(panel_class) -> dict:
    layout = _Layout()
    panel_class.draw(type("Panel", (), {"layout": layout})(), bpy.context)
    return layout.record


def test_network_and_live_panels_agree_and_live_shows_no_step_time_before_a_run(monkeypatch, tmp_path):
    assert network_data.default_network_path() is not None  # the repository ships one
    shipped = "Default network (shipped, loads when first used)"
    network, live = draw(network_panels.COURTSIDE_PT_network), draw(live_panel.COURTSIDE_PT_live)
    assert shipped in network["labels"] and f"Network: {shipped}" in live["labels"]
    assert not any("No network" in line for line in network["labels"] + live["labels"])
    assert "Step time: not run yet" in live["labels"]
    assert not any("ms/step" in line for line in live["labels"])

    monkeypatch.setattr(network_data, "default_network_candidates", lambda: [tmp_path / "missing.npz"])
    network, live = draw(network_panels.COURTSIDE_PT_network), draw(live_panel.COURTSIDE_PT_live)
    assert "No network: load or train one" in network["labels"]
    assert "Network: No network: load or train one" in live["labels"]

    status = bpy.context.window_manager.courtside_live
    status.ms_input, status.ms_network, status.ms_pose, status.ms_total = 0.25, 2.0, 0.5, 2.75
    try:
        assert "2.8 ms/step (input 0.2, network 2.0, pose 0.5)" in draw(live_panel.COURTSIDE_PT_live)["labels"]
    finally:
        status.ms_input = status.ms_network = status.ms_pose = status.ms_total = 0.0


def test_network_panel_shows_the_network_training_settings_and_progress(staged_run, tmp_path, monkeypatch):
    monkeypatch.setattr(network_data, "default_network_candidates", lambda: [staged_run.result()])
    record = draw(network_panels.COURTSIDE_PT_network)
    assert "Default network (shipped, loads when first used)" in record["labels"]
    assert [op for op, _ in record["operators"]] == ["courtside.load_network", "courtside.load_default_network"]
    assert bpy.ops.courtside.load_network(filepath=str(staged_run.result())) == {'FINISHED'}
    record = draw(network_panels.COURTSIDE_PT_network)
    assert "model.npz" in record["labels"] and "2 experts, hidden 32 x 32" in record["labels"]
    assert "Trained on: 06_02, 06_06" in record["labels"]

    bpy.context.scene.courtside.training.run_folder = str(staged_run.run_dir)  # has a checkpoint
    record = draw(network_panels.COURTSIDE_PT_network_training)
    assert {"epochs", "experts", "hidden", "seed", "device", "run_folder"} <= set(record["props"])
    assert ("courtside.train_network", "Resume (epoch 2/2)") in record["operators"]
    assert ("courtside.train_network", "Start Over") in record["operators"]

    running = TrainingSession(["a.bvh"], tmp_path / "run")
    running.progress.state, running.progress.step, running.progress.total_steps = "RUNNING", 5, 20
    monkeypatch.setattr(train_ops, "_session", running)
    train_ops.apply_progress(bpy.context.window_manager.courtside_training, running.progress)
    record = draw(network_panels.COURTSIDE_PT_network_training)
    assert "[progress 0.25] 25 %  step 5/20" in record["labels"]
    assert ("courtside.cancel_training", "Cancel (Esc)") in record["operators"]
    assert not bpy.ops.courtside.train_network.poll()  # one run at a time
