"""The extension manifest, `courtside build-extension`, and installing the zip into Blender.

Building and installing use the real tools: Blender's `blender_ext.py` from the bpy wheel, pip
for the wheels (cached under build/wheels/, so only the first run downloads), and Blender's
own install operator in a subprocess with an isolated user folder.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import shutil
import tomllib
import zipfile
from pathlib import Path

import pytest

from _blender_subprocess import run_bpy_script
from courtside import extension_build as eb
from courtside.commands import build_extension as command

MODULE = "bl_ext.user_default.courtside"


# -- Manifest ------------------------------------------------------------------------------

def committed_manifest() -> dict:
    return tomllib.loads(eb.MANIFEST_PATH.read_text())


def test_committed_manifest_declares_the_agreed_fields():
    manifest = committed_manifest()
    assert manifest["schema_version"] == "1.0.0"
    assert (manifest["id"], manifest["name"], manifest["type"]) == ("courtside", "Courtside", "add-on")
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["maintainer"] == "Courtside team"
    assert len(manifest["tagline"]) < 64 and not manifest["tagline"].endswith(".")
    assert manifest["permissions"]["files"] == "Import/export motion capture, sidecars and models"
    assert "Animation" in manifest["tags"]
    # Generated at build time only, so the source manifest serves every platform.
    assert "wheels" not in manifest and "platforms" not in manifest


@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_committed_manifest_passes_blender_validate(tmp_path):
    # validate wants a package folder, so stage the add-on with the manifest unchanged.
    stage = eb.stage_extension(stage_dir=tmp_path / "stage")
    assert (stage / "blender_manifest.toml").read_text() == eb.MANIFEST_PATH.read_text()
    assert "Success" in eb.validate_extension(stage)


def test_staged_manifest_adds_top_level_keys_before_the_first_table():
    text = eb.staged_manifest_text(eb.MANIFEST_PATH.read_text(), ["linux-x64"], ["./wheels/a-1-py3-none-any.whl"])
    staged = tomllib.loads(text)
    assert staged["platforms"] == ["linux-x64"]
    assert staged["wheels"] == ["./wheels/a-1-py3-none-any.whl"]
    assert staged["permissions"] == committed_manifest()["permissions"]


def test_source_manifest_must_not_declare_generated_keys():
    with pytest.raises(eb.ExtensionBuildError, match="must not set 'wheels'"):
        eb.staged_manifest_text('id = "x"\nwheels = []\n', ["linux-x64"], [])


@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_blender_ext_comes_from_the_bpy_wheel_not_the_repo():
    bpy_package = Path(importlib.util.find_spec("bpy").origin).resolve().parent
    assert eb.blender_ext_script().is_relative_to(bpy_package)
    assert eb.blender_valid_tags_file().is_file()
    tree = [top for top in eb.REPO_ROOT.iterdir() if top.is_dir() and top.name not in {".venv", ".venv-blender", ".git"}]
    assert not [copy for top in tree for copy in top.rglob("blender_ext.py")]


def test_bundled_pins_are_the_versions_the_tests_run_against():
    pins = eb.read_pins()
    assert pins == {name: importlib.metadata.version(name) for name in ("hidapi", "OpenEXR")}


# -- Wheels --------------------------------------------------------------------------------

def test_pip_failure_names_the_platform(tmp_path, monkeypatch):
    monkeypatch.setenv("PIP_NO_INDEX", "1")  # pip then finds nothing, with or without network.
    with pytest.raises(eb.ExtensionBuildError, match="pip download failed for windows-x64"):
        eb.fetch_wheels(["windows-x64"], cache_dir=tmp_path / "wheels")


def test_unknown_platform_is_refused(tmp_path):
    with pytest.raises(eb.ExtensionBuildError, match="unknown platform 'amiga-m68k'"):
        eb.fetch_wheels(["amiga-m68k"], cache_dir=tmp_path)


@pytest.mark.slow
def test_second_fetch_reuses_the_cache(monkeypatch):
    first = eb.fetch_wheels(["linux-x64"])
    monkeypatch.setenv("PIP_NO_INDEX", "1")  # Any pip call would now fail.
    assert eb.fetch_wheels(["linux-x64"]) == first


@pytest.mark.slow
@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_staged_manifest_lists_wheels_and_passes_validate(tmp_path):
    wheels = eb.fetch_wheels(["linux-x64"])
    stage = eb.stage_extension(["linux-x64"], wheels, stage_dir=tmp_path / "stage")
    staged = tomllib.loads((stage / "blender_manifest.toml").read_text())
    assert staged["platforms"] == ["linux-x64"]
    assert staged["wheels"] == [f"./wheels/{wheel.name}" for wheel in wheels]
    assert all((stage / path).is_file() for path in staged["wheels"])
    assert "Success" in eb.validate_extension(stage)


# -- Build ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("extension")
    (built,) = eb.build_extension(
        ["linux-x64"], output_dir=root / "dist", split_platforms=True, stage_dir=root / "stage",
    )
    assert built.platform == "linux-x64"
    return built.path


@pytest.mark.slow
def test_linux_zip_holds_the_package_and_only_the_linux_wheels(linux_zip):
    assert linux_zip.name == "courtside-0.1.0-linux_x64.zip"
    names = zipfile.ZipFile(linux_zip).namelist()
    assert {"blender_manifest.toml", "__init__.py", "core/__init__.py"} <= set(names)
    assert {"training/__main__.py", "blender/jobs/launcher.py"} <= set(names)  # the trainer runs from the extension
    wheels = [name for name in names if name.endswith(".whl")]
    assert len(wheels) == 2, wheels
    assert any(n.startswith("wheels/hidapi-0.15.0-cp311-") and "manylinux" in n for n in wheels)
    assert any(n.startswith("wheels/openexr-3.5.3-cp311-") and "manylinux" in n for n in wheels)
    # Blender ships numpy and its own pxr; a bundled usd-core would clash with it.
    assert not [n for n in names if "usd_core" in n.lower() or "pxr/" in n or "numpy" in n.lower()]
    assert "exporters/usd_skel.py" in names  # our exporter is there; it uses Blender's own pxr
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


@pytest.mark.slow
@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_linux_zip_passes_blender_validate(linux_zip):
    assert "Success" in eb.validate_extension(linux_zip)
    with zipfile.ZipFile(linux_zip) as archive:
        generated = tomllib.loads(archive.read("blender_manifest.toml").decode())["build"]["generated"]
    assert generated["platforms"] == ["linux-x64"]


def parse_command(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.mark.slow
def test_command_prints_zip_paths_and_sizes(tmp_path, capsys):
    args = parse_command("--split-platforms", "--platform", "linux-x64", "--output-dir", str(tmp_path))
    assert command.run(args) == 0
    out = capsys.readouterr().out
    assert str(tmp_path / "courtside-0.1.0-linux_x64.zip") in out and " MB" in out


def test_command_reports_expected_failure_without_traceback(tmp_path, capsys):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    args = parse_command("--platform", "linux-x64", "--output-dir", str(not_a_folder / "dist"))
    assert command.run(args) == 1
    err = capsys.readouterr().err
    assert "cannot create the output folder" in err and "Traceback" not in err


# -- Install into Blender ------------------------------------------------------------------

INSTALL_SCRIPT = f'''
    import importlib, os
    import bpy

    zip_path = sys.argv[1]
    step("install", lambda: sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True)))
    step("enabled", lambda: {MODULE!r} in bpy.context.preferences.addons)
    step("module_file", lambda: importlib.import_module({MODULE!r}).__file__)
    site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                        "python{{}}.{{}}".format(*sys.version_info[:2]), "site-packages")
    step("site_packages", lambda: sorted(os.listdir(site)))
    # Saved so the next process starts like Blender after a restart, extension enabled.
    step("save_userpref", lambda: sorted(bpy.ops.wm.save_userpref()))
    emit()
'''

RESTART_SCRIPT = f'''
    import importlib, traceback
    import bpy, addon_utils

    cmu_dir = sys.argv[1]
    # The bpy module starts on factory preferences; loading the saved ones is Blender's restart.
    if bpy.app.version >= (4, 5, 0):
        step("read_userpref", lambda: sorted(bpy.ops.wm.read_userpref()))
    else:  # the bpy 4.2 module crashes in read_userpref (any preferences): enable as Blender's start-up does
        step("read_userpref", lambda: [type(addon_utils.enable({MODULE!r}, default_set=True)).__name__])
    addons = bpy.context.preferences.addons
    step("enabled_after_restart", lambda: {MODULE!r} in addons)
    step("wheel_modules", lambda: {{name: importlib.import_module(name).__file__ for name in ("hid", "OpenEXR")}})

    def cycle():
        errors = []
        def keep(error):
            errors.append("".join(traceback.format_exception(error)))
        addon_utils.disable({MODULE!r}, default_set=True, handle_error=keep)
        after_disable = {MODULE!r} in addons
        addon_utils.enable({MODULE!r}, default_set=True, handle_error=keep)
        return {{"errors": errors, "after_disable": after_disable, "after_enable": {MODULE!r} in addons}}
    step("disable_enable", cycle)

    def import_clips():
        result = bpy.ops.courtside.import_clips(files=[{{"name": "06_02.bvh"}}], directory=cmu_dir)
        return {{
            "result": sorted(result),
            "armatures": [o.name for o in bpy.data.objects if o.type == "ARMATURE"],
            "actions": [a.name for a in bpy.data.actions],
            "clips": len(bpy.context.scene.courtside.clips),
        }}
    step("import_clips", import_clips)
    emit()
'''


@pytest.fixture(scope="module")
def user_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("blender_user")


@pytest.fixture(scope="module")
def installed(linux_zip, user_dir):
    return run_bpy_script(INSTALL_SCRIPT, user_dir, str(linux_zip))


@pytest.fixture(scope="module")
def restarted(installed, user_dir, tmp_path_factory, cmu):
    installed.value("save_userpref")
    # The import writes a sidecar next to the clip: a copy, never ../shared.
    library = tmp_path_factory.mktemp("restart_library")
    shutil.copyfile(cmu / "06_02.bvh", library / "06_02.bvh")
    return run_bpy_script(RESTART_SCRIPT, user_dir, f"{library}/")


def under(path: str, folder: Path) -> bool:
    return Path(path).resolve().is_relative_to(folder.resolve())


@pytest.mark.slow
@pytest.mark.blender
def test_zip_installs_into_the_isolated_user_folder(installed, user_dir):
    assert installed.value("install") == ["FINISHED"]
    assert installed.value("enabled"), installed.output_tail()
    module_file = installed.value("module_file")
    assert under(module_file, user_dir / "extensions" / "user_default" / "courtside"), module_file
    assert not under(module_file, eb.REPO_ROOT)
    site_packages = installed.value("site_packages")
    assert any(name.startswith("hid.") for name in site_packages), site_packages
    assert any(name.startswith("OpenEXR.") for name in site_packages), site_packages


@pytest.mark.slow
@pytest.mark.blender
def test_bundled_wheels_import_from_the_extension_site_packages(restarted, user_dir):
    assert restarted.value("read_userpref") in (["FINISHED"], ["module"])  # "module": bpy 4.2, see the script
    assert restarted.value("enabled_after_restart"), restarted.output_tail()
    local = user_dir / "extensions" / ".local"
    for name, module_file in restarted.value("wheel_modules").items():
        assert under(module_file, local), f"{name} imported from {module_file}, not {local}"


@pytest.mark.slow
@pytest.mark.blender
def test_extension_unregisters_and_registers_again(restarted):
    cycle = restarted.value("disable_enable")
    assert not cycle["errors"], "\n".join(cycle["errors"]) + restarted.output_tail()
    assert cycle["after_disable"] is False and cycle["after_enable"] is True


@pytest.mark.slow
@pytest.mark.blender
def test_import_operator_runs_from_the_installed_copy(restarted):
    imported = restarted.value("import_clips")
    assert imported["result"] == ["FINISHED"], restarted.output_tail()
    assert imported["armatures"], imported
    assert "06_02" in imported["actions"], imported
    assert imported["clips"] == 1, imported
