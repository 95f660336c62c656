"""Build the Courtside extension zips with Blender's own extension tool.

Stages, in order:
1. `fetch_wheels`: pip-download the bundled wheels (hidapi, OpenEXR) per Blender platform into a cache.
2. `stage_extension`: copy `addon/` as the package root, `training/` and `presets/` into it (the
   add-on runs the trainer from its own folder: `addon/blender/jobs/launcher.py`), add the wheels and a
   manifest that lists them.
3. `validate_extension`: Blender's `blender_ext.py validate` on the staged folder.
4. `build_extension`: Blender's `blender_ext.py build`, one zip per platform when split.

Every expected failure raises `ExtensionBuildError` with a message naming the stage that failed.
Blender's tool is run from the installed `bpy` wheel (never copied here), in a subprocess, so
this module does not import `bpy`.
"""
from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
ADDON_DIR = REPO_ROOT / "addon"
TRAINING_DIR = REPO_ROOT / "training"
PRESETS_DIR = REPO_ROOT / "presets"
MANIFEST_PATH = REPO_ROOT / "blender_manifest.toml"
PYPROJECT_PATH = REPO_ROOT / "pyproject.toml"
STAGE_DIR = REPO_ROOT / "build" / "extension"
WHEEL_CACHE_DIR = REPO_ROOT / "build" / "wheels"
OUTPUT_DIR = REPO_ROOT / "dist"

MANIFEST_NAME = "blender_manifest.toml"
# Copied into the staged package folder under their own names (the trainer and the shipped presets).
BUNDLED_FOLDERS = (TRAINING_DIR, PRESETS_DIR)
_IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc")

# Bundled in the zip; versions come from pyproject.toml so the two never drift.
# numpy ships with Blender and usd-core would clash with Blender's own `pxr`: never bundled.
BUNDLED_DISTRIBUTIONS = ("hidapi", "OpenEXR")

# Blender platform -> pip platform tags holding cp311 wheels of the pins (checked on PyPI:
# OpenEXR 3.5.3 is manylinux_2_28 only, hidapi 0.15.0 manylinux_2_17 only, hence two tags;
# pip widens a macOS tag to older macOS releases by itself, not a manylinux one).
PLATFORM_WHEEL_TAGS: dict[str, tuple[str, ...]] = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-x64": ("macosx_11_0_x86_64",),
    "macos-arm64": ("macosx_11_0_arm64",),
}
ALL_PLATFORMS = tuple(PLATFORM_WHEEL_TAGS)
PYTHON_VERSION = "3.11"


class ExtensionBuildError(Exception):
    """An expected build failure; the message says which stage failed and why."""


@dataclass(frozen=True)
class BuiltZip:
    path: Path
    platform: str | None  # None for a zip that serves every staged platform.

    @property
    def size(self) -> int:
        return self.path.stat().st_size


# -- Blender's extension tool --------------------------------------------------------------

def _bpy_package_dir() -> Path:
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.origin:
        raise ExtensionBuildError("the bpy module is not installed; it provides Blender's extension tool")
    return Path(spec.origin).resolve().parent


def blender_ext_script() -> Path:
    """Path of `blender_ext.py` inside the installed bpy wheel (`bpy/<version>/scripts/...`)."""
    relative = "scripts/addons_core/bl_pkg/cli/blender_ext.py"
    package = _bpy_package_dir()
    # Walk up a little: once imported, bpy reports `bpy/<version>/scripts/modules/bpy/`.
    for folder in (package, *package.parents[:4]):
        candidates = sorted((*folder.glob(relative), *folder.glob(f"*/{relative}")))
        if candidates:
            return candidates[-1]
    raise ExtensionBuildError(f"blender_ext.py not found in the bpy package at {package}")


def blender_valid_tags_file() -> Path:
    """Blender's list of valid tags, which `blender --command extension` enforces by default."""
    scripts = blender_ext_script().parents[3]
    return scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"


def run_blender_ext(*arguments: str) -> str:
    """Run `blender_ext.py` with `arguments`; return its output or raise naming the sub-command."""
    command = [sys.executable, str(blender_ext_script()), *arguments]
    result = subprocess.run(command, capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise ExtensionBuildError(f"blender_ext.py {arguments[0]} failed:\n{output}")
    return output


def validate_extension(path: Path) -> str:
    """Validate a staged folder or a built zip with Blender's own rules and tag list."""
    return run_blender_ext("validate", "--valid-tags", str(blender_valid_tags_file()), str(path))


# -- Wheels --------------------------------------------------------------------------------

def read_pins(pyproject: Path = PYPROJECT_PATH) -> dict[str, str]:
    """The exact `name==version` pins of the bundled distributions, from pyproject.toml."""
    try:
        dependencies = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    except (OSError, KeyError, tomllib.TOMLDecodeError) as error:
        raise ExtensionBuildError(f"cannot read the dependency pins from {pyproject}: {error!r}") from error
    pins = {}
    for requirement in dependencies:
        match = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s;]+)\s*", requirement)
        if match and match[1] in BUNDLED_DISTRIBUTIONS:
            pins[match[1]] = match[2]
    missing = [name for name in BUNDLED_DISTRIBUTIONS if name not in pins]
    if missing:
        raise ExtensionBuildError(f"pyproject.toml has no '==' pin for {', '.join(missing)}")
    return pins


def _wheel_prefix(name: str, version: str) -> str:
    # Wheel file names use the normalised project name: `OpenEXR` -> `openexr`.
    return f"{re.sub(r'[-_.]+', '_', name).lower()}-{version}-"


def _cached_wheels(folder: Path, pins: dict[str, str]) -> list[Path] | None:
    """The wheels in `folder` matching every pin, or None when one is missing."""
    wheels = []
    for name, version in pins.items():
        prefix = _wheel_prefix(name, version)
        matches = sorted(p for p in folder.glob("*.whl") if p.name.lower().startswith(prefix))
        if not matches:
            return None
        wheels.append(matches[0])
    return wheels


def _pip_download(platform: str, pins: dict[str, str], folder: Path) -> None:
    platform_flags = [flag for tag in PLATFORM_WHEEL_TAGS[platform] for flag in ("--platform", tag)]
    command = [
        sys.executable, "-m", "pip", "download", "--disable-pip-version-check",
        "--only-binary=:all:", "--no-deps",
        "--python-version", PYTHON_VERSION, "--implementation", "cp", *platform_flags,
        *(f"{name}=={version}" for name, version in pins.items()),
        "-d", str(folder),
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        lines = result.stderr.strip().splitlines()
        detail = "\n".join([line for line in lines if line.startswith("ERROR")] or lines[-5:])
        raise ExtensionBuildError(f"pip download failed for {platform} ({', '.join(pins)}):\n{detail}")


def fetch_wheels(
    platforms: tuple[str, ...] | list[str],
    pins: dict[str, str] | None = None,
    cache_dir: Path = WHEEL_CACHE_DIR,
) -> list[Path]:
    """Wheels for every platform, downloaded once into `cache_dir/<platform>/` and reused."""
    pins = read_pins() if pins is None else pins
    wheels: list[Path] = []
    for platform in platforms:
        check_platform(platform)
        folder = cache_dir / platform
        found = _cached_wheels(folder, pins)
        if found is None:
            _make_folder(folder, "wheel cache")
            _pip_download(platform, pins, folder)
            found = _cached_wheels(folder, pins)
        if found is None:
            raise ExtensionBuildError(f"pip reported success but left no {platform} wheels in {folder}")
        wheels.extend(found)
    return wheels


def check_platform(platform: str) -> None:
    if platform not in PLATFORM_WHEEL_TAGS:
        raise ExtensionBuildError(f"unknown platform {platform!r}; choose from {', '.join(ALL_PLATFORMS)}")


# -- Staging -------------------------------------------------------------------------------

def _toml_string_list(values: list[str]) -> str:
    return "[" + ", ".join(f'"{value}"' for value in values) + "]"


def staged_manifest_text(source_text: str, platforms: list[str], wheel_paths: list[str]) -> str:
    """The source manifest with `platforms` and `wheels` added as top-level keys."""
    source = tomllib.loads(source_text)
    for key in ("platforms", "wheels"):
        if key in source:
            raise ExtensionBuildError(f"{MANIFEST_NAME} must not set '{key}': the build generates it")
    added = []
    if platforms:
        added.append(f"platforms = {_toml_string_list(platforms)}")
    if wheel_paths:
        added.append(f"wheels = {_toml_string_list(wheel_paths)}")
    if not added:
        return source_text
    # Top-level keys must come before the first [table], or TOML files them under that table.
    lines = source_text.splitlines(keepends=True)
    first_table = next((i for i, line in enumerate(lines) if line.lstrip().startswith("[")), len(lines))
    block = "# Generated by `courtside build-extension`.\n" + "\n".join(added) + "\n\n"
    text = "".join(lines[:first_table]) + block + "".join(lines[first_table:])
    staged = tomllib.loads(text)
    if staged.get("platforms", []) != platforms or staged.get("wheels", []) != wheel_paths:
        raise ExtensionBuildError(f"could not add platforms and wheels to {MANIFEST_NAME} as top-level keys")
    return text


def stage_extension(
    platforms: tuple[str, ...] | list[str] = (),
    wheels: tuple[Path, ...] | list[Path] = (),
    stage_dir: Path = STAGE_DIR,
    addon_dir: Path = ADDON_DIR,
    manifest: Path = MANIFEST_PATH,
    bundled: tuple[Path, ...] | list[Path] = BUNDLED_FOLDERS,
) -> Path:
    """A fresh folder laid out as the zip root: the add-on package with `training/` and `presets/`
    inside it (folders of `bundled` that exist), `wheels/` and the manifest."""
    if not (addon_dir / "__init__.py").is_file():
        raise ExtensionBuildError(f"staging failed: {addon_dir} is not a Python package")
    for folder in bundled:
        if (addon_dir / folder.name).exists():
            raise ExtensionBuildError(f"staging failed: {addon_dir} already has a '{folder.name}' entry, "
                                      f"which would clash with the bundled {folder}")
    text = staged_manifest_text(manifest.read_text(), list(platforms), [f"./wheels/{w.name}" for w in wheels])
    try:
        if stage_dir.exists():
            shutil.rmtree(stage_dir)
        shutil.copytree(addon_dir, stage_dir, ignore=_IGNORED)
        for folder in bundled:
            if folder.is_dir():
                shutil.copytree(folder, stage_dir / folder.name, ignore=_IGNORED)
        (stage_dir / "wheels").mkdir(exist_ok=True)
        for wheel in wheels:
            shutil.copy2(wheel, stage_dir / "wheels" / wheel.name)
        (stage_dir / MANIFEST_NAME).write_text(text)
    except OSError as error:
        raise ExtensionBuildError(f"staging into {stage_dir} failed: {error}") from error
    return stage_dir


# -- Build ---------------------------------------------------------------------------------

def _zip_name(manifest: Path, platform: str | None) -> str:
    data = tomllib.loads(manifest.read_text())
    suffix = f"-{platform.replace('-', '_')}" if platform else ""
    return f"{data['id']}-{data['version']}{suffix}.zip"


def build_extension(
    platforms: tuple[str, ...] | list[str] = ALL_PLATFORMS,
    output_dir: Path = OUTPUT_DIR,
    split_platforms: bool = False,
    stage_dir: Path = STAGE_DIR,
    wheel_cache_dir: Path = WHEEL_CACHE_DIR,
    addon_dir: Path = ADDON_DIR,
) -> list[BuiltZip]:
    """Fetch, stage, validate and build; return the zips written to `output_dir`."""
    platforms = list(dict.fromkeys(platforms))  # Keep order, drop repeats.
    if not platforms:
        raise ExtensionBuildError("no platform selected")
    _make_folder(output_dir, "output folder")  # Fail before any download when it cannot exist.
    wheels = fetch_wheels(platforms, cache_dir=wheel_cache_dir)
    stage = stage_extension(platforms, wheels, stage_dir=stage_dir, addon_dir=addon_dir)
    validate_extension(stage)
    arguments = ["build", "--source-dir", str(stage), "--output-dir", str(output_dir)]
    if split_platforms:
        arguments.append("--split-platforms")
    run_blender_ext(*arguments, "--valid-tags", str(blender_valid_tags_file()))
    return _built_zips(stage / MANIFEST_NAME, output_dir, platforms if split_platforms else [None])


def _make_folder(folder: Path, role: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ExtensionBuildError(f"cannot create the {role} {folder}: {error}") from error


def _built_zips(manifest: Path, output_dir: Path, platforms: list[str | None]) -> list[BuiltZip]:
    zips = [BuiltZip(output_dir / _zip_name(manifest, platform), platform) for platform in platforms]
    missing = [str(z.path) for z in zips if not z.path.is_file()]
    if missing:
        raise ExtensionBuildError(f"blender_ext.py build did not write {', '.join(missing)}")
    return zips

