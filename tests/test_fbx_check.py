"""The binary FBX structure check: files written by a small independent writer here (the FBX 7.x
node layout), the damage Blender's importer choked on, and random mutations."""
from __future__ import annotations

import random
import struct
import zlib

import pytest

from addon.core.errors import CourtsideError
from addon.core.fbx_check import MAGIC, check_fbx


def node(name: bytes, props: list[bytes], children: list = (), wide: bool = False, start: int = 0) -> bytes:
    """One node record at byte `start` of the file (end offsets are absolute)."""
    head = struct.Struct("<QQQB" if wide else "<IIIB")
    body = b"".join(props)
    offset = start + head.size + len(name) + len(body)
    nested = b""
    for child in children:
        c = node(*child, wide=wide, start=offset + len(nested))
        nested += c
    if children:
        nested += bytes(head.size)  # the null record closing the nested list
    end = offset + len(nested)
    return head.pack(end, len(props), len(body), len(name)) + name + body + nested


def fbx(version=7400, top=None) -> bytes:
    wide = version >= 7500
    head = MAGIC + struct.pack("<I", version)
    top = top if top is not None else [
        (b"FBXHeaderExtension", [b"I" + struct.pack("<i", 1003)], [(b"FBXVersion", [b"I" + struct.pack("<i", version)])]),
        (b"Objects", [], [(b"Geometry", [b"L" + struct.pack("<q", 7), b"S" + struct.pack("<I", 4) + b"Mesh",
                                         b"d" + struct.pack("<III", 3, 0, 24) + struct.pack("<3d", 1, 2, 3),
                                         b"i" + struct.pack("<III", 1000, 1, len(z := zlib.compress(bytes(4000))))
                                         + z])]),
    ]
    out = head
    for item in top:
        out += node(*item, wide=wide, start=len(out))
    return out + bytes(25 if wide else 13) + b"footer"


@pytest.mark.parametrize("version", [7400, 7500])
def test_well_formed_files_pass(tmp_path, version):
    path = tmp_path / "ok.fbx"
    path.write_bytes(fbx(version))
    assert check_fbx(path) == version


@pytest.mark.parametrize("data, problem", [
    (b"; FBX 7.4.0 project file\nObjects: {\n}\n", "ASCII FBX"),
    (b"PK\x03\x04" + bytes(100), "not a binary FBX"),
    (MAGIC + b"\x01", "ends inside its header"),
    (MAGIC + struct.pack("<I", 42) + bytes(13), "unsupported FBX version 42"),
    (MAGIC + struct.pack("<I", 7400) + bytes(range(256)) * 8, "damaged FBX file"),
    (MAGIC + struct.pack("<I", 7400) + struct.pack("<IIIB", 0xFFFFFFF0, 0, 0, 1) + b"A" + bytes(13),
     "end offset 4294967280 lies outside"),
    (MAGIC + struct.pack("<I", 7400), "ends without its closing record"),
])
def test_damage_is_named(tmp_path, data, problem):
    path = tmp_path / "bad.fbx"
    path.write_bytes(data)
    with pytest.raises(CourtsideError, match=problem) as info:
        check_fbx(path)
    assert str(path) in str(info.value)


def test_an_array_declaring_more_than_its_bytes_can_hold_is_refused(tmp_path):
    z = zlib.compress(bytes(16))
    huge = b"d" + struct.pack("<III", 900_000_000, 1, len(z)) + z  # 7.2 GB from 20 bytes
    path = tmp_path / "bomb.fbx"
    path.write_bytes(fbx(top=[(b"Objects", [huge])]))
    with pytest.raises(CourtsideError, match="compressed array of .* declares 900000000 values"):
        check_fbx(path)
    raw = b"f" + struct.pack("<III", 10, 0, 8) + bytes(8)  # 10 floats stored in 8 bytes
    path.write_bytes(fbx(top=[(b"Objects", [raw])]))
    with pytest.raises(CourtsideError, match="array of 10 values stores 8 bytes"):
        check_fbx(path)


def test_truncations_and_mutations_raise_only_named_errors(tmp_path):
    good = fbx()
    path = tmp_path / "m.fbx"
    rnd = random.Random(3)
    refused = 0
    for n in range(400):
        data = bytearray(good)
        if n % 4 == 0:
            data = data[:rnd.randrange(len(MAGIC), len(data) - 20)]
        else:
            for _ in range(rnd.randint(1, 4)):
                data[rnd.randrange(len(MAGIC) + 4, len(data))] = rnd.randrange(256)
        path.write_bytes(bytes(data))
        try:
            check_fbx(path)
        except CourtsideError:
            refused += 1
    assert refused >= 100  # every truncation inside the nodes, and most header hits
