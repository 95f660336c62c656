"""A structural check of binary FBX files, before Blender's importer sees them.

Blender's FBX importer trusts the file: a binary FBX header followed by junk, or a node whose
offsets or array lengths point far past the end, sends it allocating gigabytes. This walks the
node records the way the format lays them out (a node: end offset, property count, property
bytes, name, properties, nested nodes, a null record) and checks that every offset stays inside
its parent, every property parses to exactly its declared bytes, and every array's declared size
is what its bytes can hold (zlib packs at most about 1032:1). Nothing is decompressed and nothing
is allocated by size: the cost is one pass over the node headers.

The layout is the one of the FBX SDK's binary format (version 7.x: 32-bit offsets below 7500,
64-bit from 7500), as documented by Blender's own io_scene_fbx reader and the FBX SDK.
"""
from __future__ import annotations

import struct
from pathlib import Path

from .errors import CourtsideError

MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
MAX_DEPTH = 64  # real files nest about 6 deep
MAX_ARRAY_BYTES = 1 << 30  # one property array, decompressed
ZLIB_MAX_RATIO = 1032  # deflate's best case: 258 bytes from 2 bits, plus headers
_SCALARS = {b"Y": 2, b"C": 1, b"I": 4, b"F": 4, b"D": 8, b"L": 8}
_ARRAYS = {b"f": 4, b"d": 8, b"l": 8, b"i": 4, b"b": 1, b"c": 1}
_BLOBS = (b"S", b"R")


def check_fbx(path) -> int:
    """Raise a CourtsideError naming `path` and the problem unless it is a well-formed binary FBX;
    returns its version (e.g. 7400)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise CourtsideError(f"cannot read the FBX file ({exc.strerror or exc})", path) from None
    if not data.startswith(MAGIC):
        if data.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b";"):
            raise CourtsideError("ASCII FBX files cannot be read by Blender's FBX importer; "
                                 "export the file as binary FBX", path)
        raise CourtsideError("not a binary FBX file (no 'Kaydara FBX Binary' header)", path)
    if len(data) < len(MAGIC) + 4:
        raise CourtsideError("the FBX file ends inside its header", path)
    (version,) = struct.unpack_from("<I", data, len(MAGIC))
    if not 6000 <= version < 10000:
        raise CourtsideError(f"unsupported FBX version {version} (Blender reads 7.1 and newer)", path)
    _Walker(data, path, version).top_level()
    return version


class _Walker:
    def __init__(self, data: bytes, path: Path, version: int):
        self.data, self.path = data, path
        self.wide = version >= 7500
        self.header = struct.Struct("<QQQB" if self.wide else "<IIIB")
        self.null = self.header.size  # a null record: a node header of zeros (13 or 25 bytes)

    def fail(self, problem: str, offset: int):
        raise CourtsideError(f"damaged FBX file: {problem} at byte {offset}", self.path)

    def top_level(self) -> None:
        offset = len(MAGIC) + 4
        end = len(self.data)
        while True:
            if offset + self.null > end:
                self.fail("the node list ends without its closing record", offset)
            if self._is_null(offset):
                return  # the footer that follows is not needed to read the file
            offset = self.node(offset, end, 1)

    def _is_null(self, offset: int) -> bool:
        return not any(self.data[offset:offset + self.null])

    def node(self, offset: int, limit: int, depth: int) -> int:
        """Check the node record at `offset` (inside its parent, which ends at `limit`); its end."""
        if depth > MAX_DEPTH:
            self.fail(f"nodes nested more than {MAX_DEPTH} deep", offset)
        if offset + self.header.size > limit:
            self.fail("a node record runs past its parent", offset)
        end, count, length, name_length = self.header.unpack_from(self.data, offset)
        if not offset + self.header.size <= end <= limit:
            self.fail(f"a node's end offset {end} lies outside its parent (which ends at {limit})", offset)
        cursor = offset + self.header.size + name_length
        properties_end = cursor + length
        if properties_end > end:
            self.fail("a node's properties run past the node", offset)
        if count > length:  # every property takes at least one byte (its type code)
            self.fail(f"a node declares {count} properties in {length} bytes", offset)
        for _ in range(count):
            cursor = self.property(cursor, properties_end)
        if cursor != properties_end:
            self.fail("a node's properties do not fill their declared length", offset)
        if cursor == end:
            return end
        # nested nodes, then a null record closing them
        while True:
            if cursor + self.null > end:
                self.fail("nested nodes end without their closing record", cursor)
            if cursor + self.null == end and self._is_null(cursor):
                return end
            cursor = self.node(cursor, end - self.null, depth + 1)

    def property(self, cursor: int, limit: int) -> int:
        if cursor >= limit:
            self.fail("a property runs past its node", cursor)
        code = self.data[cursor:cursor + 1]
        cursor += 1
        if code in _SCALARS:
            cursor += _SCALARS[code]
        elif code in _BLOBS:
            if cursor + 4 > limit:
                self.fail("a string property runs past its node", cursor)
            (size,) = struct.unpack_from("<I", self.data, cursor)
            cursor += 4 + size
        elif code in _ARRAYS:
            if cursor + 12 > limit:
                self.fail("an array property runs past its node", cursor)
            count, encoding, stored = struct.unpack_from("<III", self.data, cursor)
            cursor += 12
            size = count * _ARRAYS[code]
            if encoding == 0 and stored != size:
                self.fail(f"an array of {count} values stores {stored} bytes", cursor)
            if encoding == 1 and size > stored * ZLIB_MAX_RATIO + 64:
                self.fail(f"a compressed array of {stored} bytes declares {count} values", cursor)
            if encoding not in (0, 1):
                self.fail(f"an array has unknown encoding {encoding}", cursor)
            if size > MAX_ARRAY_BYTES:
                self.fail(f"an array declares {count} values ({size / 2 ** 30:.1f} GiB)", cursor)
            cursor += stored
        else:
            self.fail(f"unknown property type {code!r}", cursor - 1)
        if cursor > limit:
            self.fail("a property runs past its node", cursor)
        return cursor


__all__ = ["check_fbx", "MAGIC"]
