"""EXR bone textures of a real CMU take: lossless float32, read back bit for bit."""
import os
from fractions import Fraction

import numpy as np
import OpenEXR
import pytest

from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.retime import resample
from addon.exporters.exr_texture import read_bone_texture, write_bone_texture
from clip_take import take_from_clip


@pytest.fixture(scope="module")
def take(cmu):
    clip = resample(load_clip(cmu / "06_02.bvh"), 30.0)
    return take_from_clip(clip, name="06_02 dribble").with_frames(slice(0, 120))


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("space", ["world", "local"])
def test_texture_reads_back_exactly(tmp_path, take, space):
    path = write_bone_texture(tmp_path / "take.exr", take, space=space)
    tex = read_bone_texture(path)
    rot, pos = take.world() if space == "world" else (take.rotations, take.translations)
    assert tex.positions.dtype == tex.rotations.dtype == np.float32
    assert np.array_equal(tex.positions, pos.astype(np.float32))
    assert np.array_equal(tex.rotations, rot.astype(np.float32))
    assert tex.positions.shape == (120, 31, 3) and tex.rotations.shape == (120, 31, 4)
    assert tex.names == take.skeleton.names and tex.parents == tuple(take.skeleton.parents.tolist())
    assert (tex.fps, tex.frame_start, tex.frame_end, tex.space) == (30.0, 0, 119, space)
    assert tex.take_name == "06_02 dribble"
    assert leftovers(tmp_path) == ["take.exr"]


def test_file_layout_for_other_readers(tmp_path, take):
    """Rows are frames, columns bones, Q is x y z w, ZIP compressed: checked with OpenEXR itself."""
    path = write_bone_texture(tmp_path / "take.exr", take)
    image = OpenEXR.File(str(path), separate_channels=True)
    header, channels = image.header(), image.channels()
    assert sorted(channels) == ["P.B", "P.G", "P.R", "Q.A", "Q.B", "Q.G", "Q.R"]
    assert channels["P.R"].pixels.shape == (120, 31)  # height = frames, width = bones
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    assert header["courtside:quaternion"] == "xyzw" and header["courtside:space"] == "world"
    assert header["courtside:boneNames"] == list(take.skeleton.names)
    assert (header["fps"], header["frameStart"], header["frameEnd"]) == (30.0, 0, 119)
    assert header["framesPerSecond"] == Fraction(30, 1)
    rot, pos = take.world()
    frame, bone = 57, take.skeleton.index("RightHand")
    assert channels["P.B"].pixels[frame, bone] == np.float32(pos[frame, bone, 2])
    assert channels["Q.A"].pixels[frame, bone] == np.float32(rot[frame, bone, 0])  # w last
    assert channels["Q.R"].pixels[frame, bone] == np.float32(rot[frame, bone, 1])
    assert pos[:, bone, 2].max() > 1.0  # a real hand, in metres, Z up


def test_existing_file_needs_overwrite(tmp_path, take):
    path = write_bone_texture(tmp_path / "take.exr", take.with_frames(slice(0, 10)))
    before = path.read_bytes()
    with pytest.raises(CourtsideError, match="exists; pass overwrite") as exc:
        write_bone_texture(path, take)
    assert exc.value.path == str(path)
    assert path.read_bytes() == before
    write_bone_texture(path, take, overwrite=True)
    assert read_bone_texture(path).frame_end == 119 and leftovers(tmp_path) == ["take.exr"]


@pytest.mark.parametrize("where", ["parent_is_a_file", "missing_folder"])
def test_unwritable_place_is_a_clear_error(tmp_path, take, where):
    (tmp_path / "file").write_text("not a folder")
    path = tmp_path / ("file" if where == "parent_is_a_file" else "missing") / "take.exr"
    with pytest.raises(CourtsideError, match="cannot write here") as exc:
        write_bone_texture(path, take)
    assert exc.value.path == str(path) and str(path) in str(exc.value)
    assert leftovers(tmp_path) == ["file"]


def test_a_failed_rename_leaves_no_temporary_file(tmp_path, take, monkeypatch):
    def refuse(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", refuse)
    path = tmp_path / "take.exr"
    with pytest.raises(CourtsideError, match="No space left") as exc:
        write_bone_texture(path, take)
    assert exc.value.path == str(path)
    assert leftovers(tmp_path) == []


def test_bad_requests_are_errors(tmp_path, take):
    path = tmp_path / "take.exr"
    with pytest.raises(CourtsideError, match="'06_02 dribble' is empty") as exc:
        write_bone_texture(path, take.with_frames(slice(0, 0)))
    assert exc.value.path == str(path)
    with pytest.raises(CourtsideError, match="space must be"):
        write_bone_texture(path, take, space="bone")
    with pytest.raises(CourtsideError, match="must end in .exr"):
        write_bone_texture(tmp_path / "take.png", take)
    assert leftovers(tmp_path) == []


def test_reading_a_foreign_or_broken_file_is_an_error(tmp_path):
    plain = tmp_path / "plain.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"R": np.zeros((4, 4), np.float32)}).write(str(plain))
    with pytest.raises(CourtsideError, match="not a Courtside bone texture") as exc:
        read_bone_texture(plain)
    assert exc.value.path == str(plain)
    broken = tmp_path / "broken.exr"
    broken.write_bytes(b"not an exr at all")
    with pytest.raises(CourtsideError, match="cannot read the EXR file"):
        read_bone_texture(broken)
    with pytest.raises(CourtsideError, match="no such bone texture"):
        read_bone_texture(tmp_path / "missing.exr")
