"""Hostile inputs for `probe_reliability.py`, made from a seed (nothing here reads ../shared but the
CMU clip it is given, which it only reads).

Each generator returns a list of `Case(label, path, valid)`: `valid` is True for inputs a correct
product must accept (a CRLF + tab BVH, float64 weights), False for ones it must refuse.
"""
from __future__ import annotations

import json
import pickle
import random
import re
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

JUNK = ["nan", "inf", "-inf", "1e308", "-1e999", "1e300", "9" * 400, "{", "}", "JOINT", "End Site", "OFFSET",
        "CHANNELS 9", "MOTION", "Frames: -3", "Frame Time: 0", "0x1F", "", "\u00e9", "-0", "1_0", "1e-9"]


@dataclass
class Case:
    label: str
    path: str
    valid: bool | None = False  # None: either a clean refusal or a plausible result is right


def base_bvh(cmu_clip: Path, frames: int) -> str:
    """The clip's hierarchy with its first `frames` motion lines (a small, real, valid file)."""
    lines = cmu_clip.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    head = lines[:start + 1]
    head[start - 1] = f"Frames: {frames}"
    return "\n".join(head + lines[start + 1:start + 1 + frames]) + "\n"


def _write(folder: Path, name: str, data) -> str:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
    return str(path)


# -- BVH ---------------------------------------------------------------------------------------------

def mutate_bvh(text: str, rnd: random.Random) -> tuple[str, bytes]:
    """One random mutation (or a few): its name and the damaged bytes."""
    lines = text.split("\n")
    op = rnd.randrange(10)
    i = rnd.randrange(len(lines))
    if op == 0:
        data = text.encode()[:rnd.randrange(len(text))]
        return "truncated", data
    if op == 1:
        data = bytearray(text.encode())
        for _ in range(rnd.randint(1, 12)):
            data[rnd.randrange(len(data))] = rnd.randrange(256)
        return "byte flips", bytes(data)
    if op == 2:
        del lines[i]
        name = "line deleted"
    elif op == 3:
        lines.insert(i, lines[rnd.randrange(len(lines))])
        name = "line duplicated"
    elif op == 4:
        tokens = lines[i].split() or [""]
        tokens[rnd.randrange(len(tokens))] = rnd.choice(JUNK)
        lines[i] = " ".join(tokens)
        name = "token replaced"
    elif op == 5:
        j = rnd.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        name = "lines swapped"
    elif op == 6:
        k = next(n for n, line in enumerate(lines) if line.startswith("Frames:"))
        lines[k] = f"Frames: {rnd.choice([0, -1, 1, 39, 41, 10 ** 9, 2 ** 63, 'x'])}"
        name = "frame count"
    elif op == 7:
        lines[i] = lines[i] + " " + rnd.choice(JUNK)
        name = "junk appended"
    elif op == 8:
        body = next(n for n, line in enumerate(lines) if line.startswith("Frame Time")) + 1
        k = rnd.randrange(body, len(lines) - 1)
        lines[k] = " ".join(rnd.choice(["nan", "inf", "1e300", "-1e300", "1e7"]) for _ in lines[k].split())
        name = "absurd motion values"
    else:
        lines = [line.replace(rnd.choice("0123456789"), rnd.choice(JUNK[:6])) for line in lines]
        name = "digits replaced"
    return name, "\n".join(lines).encode("utf-8", "surrogatepass")


def malformed_bvh(folder: Path, base: str, count: int, rnd: random.Random) -> list[Case]:
    cases = []
    for n in range(count):
        name, data = mutate_bvh(base, rnd)
        cases.append(Case(f"#{n} {name}", _write(folder, f"m{n:03d}.bvh", data)))
    return cases


def absurd_bvh(folder: Path, base: str) -> list[Case]:
    """Hand-made absurd or odd-but-valid files."""
    lines = base.split("\n")
    ft = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    motion = [line for line in lines[ft + 1:] if line.strip()]
    channels = len(motion[0].split())

    def with_time(value):
        return "\n".join(lines[:ft] + [f"Frame Time: {value}"] + lines[ft + 1:])

    def with_motion(rows, frames=None):
        head = lines[:ft + 1]
        head[ft - 1] = f"Frames: {len(rows) if frames is None else frames}"
        return "\n".join(head + rows) + "\n"

    def scaled(factor):
        return with_motion([" ".join(f"{float(v) * factor:g}" for v in row.split()) for row in motion])

    def chain(joints):
        parts = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition "
                 "Zrotation Yrotation Xrotation"]
        for j in range(1, joints):
            parts += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Yrotation Xrotation"]
        parts += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * joints
        values = " ".join(["0"] * (6 + 3 * (joints - 1)))
        return "\n".join(parts + ["MOTION", "Frames: 2", "Frame Time: 0.033333", values, values]) + "\n"

    made = {
        "Frame Time 1e-9": with_time("1e-9"),
        "Frame Time 1e-5": with_time("0.00001"),
        "Frame Time 0": with_time("0"),
        "Frame Time -0.01": with_time("-0.01"),
        "Frame Time 1000": with_time("1000"),
        "Frame Time nan": with_time("nan"),
        "motion values x1e300": scaled(1e300),
        "motion values x1e7": scaled(1e7),
        "motion values nan": with_motion(["nan " * channels] * len(motion)),
        "motion values inf": with_motion([" ".join(["inf"] * channels)] * len(motion)),
        "offsets 1e7": "\n".join(re.sub(r"OFFSET.*", "OFFSET 1e7 1e7 1e7", line) if n < 12 else line
                                  for n, line in enumerate(lines)),
        "one frame": with_motion(motion[:1]),
        "two frames": with_motion(motion[:2]),
        "Frames: 0": with_motion([], 0),
        "Frames: 1e9 declared, 40 present": with_motion(motion, 10 ** 9),
        "no MOTION section": "\n".join(lines[:ft - 2]) + "\n",
        "all offsets zero": "\n".join("OFFSET 0 0 0" if line.strip().startswith("OFFSET") else line
                                      for line in lines),
        "5000-joint chain": chain(5000),
        "1000-joint chain": chain(1000),
        "one 2 MB line": "HIERARCHY\nROOT " + "x" * 2_000_000 + "\n",
        "empty": "",
        "only whitespace": " \n\t\n" * 1000,
    }
    legal = {"one frame", "two frames", "1000-joint chain", "5000-joint chain", "all offsets zero", "motion values x1e7"}
    cases = [Case(label, _write(folder, f"a{n:02d}.bvh", text), valid=None if label in legal else False)
             for n, (label, text) in enumerate(made.items())]
    crlf = base.replace("\n", "\r\n").replace("    ", "\t").replace(" ", "\t")
    cases.append(Case("valid: CRLF + tabs", _write(folder, "valid_crlf_tabs.bvh", crlf), valid=True))
    cases.append(Case("valid: as shipped (120 fps clip)", _write(folder, "valid_plain.bvh", base), valid=True))
    return cases


def fbx_junk(folder: Path, base: str, count: int, rnd: random.Random) -> list[Case]:
    binary = b"Kaydara FBX Binary  \x00\x1a\x00" + struct.pack("<I", 7400)
    makers = [
        ("random bytes", lambda: rnd.randbytes(rnd.randint(1, 200_000))),
        ("binary header + random", lambda: binary + rnd.randbytes(rnd.randint(0, 50_000))),
        ("binary header only", lambda: binary),
        ("binary header, huge record offsets", lambda: binary + struct.pack("<III", 2 ** 32 - 1, 2 ** 31, 2 ** 31)
         + b"\x05Objects" + rnd.randbytes(64)),
        ("ASCII FBX junk", lambda: ("; FBX 7.4.0 project file\nFBXHeaderExtension:  {\n" +
                                    "".join(rnd.choice(["{", "}", "Objects: ", "Model: 1, \"x\" {", "\n", "a"])
                                            for _ in range(rnd.randint(10, 5000)))).encode()),
        ("a BVH renamed .fbx", lambda: base.encode()),
        ("a zip renamed .fbx", lambda: _zip_bytes()),
        ("empty", lambda: b""),
        ("truncated binary magic", lambda: binary[:rnd.randint(1, len(binary) - 1)]),
    ]
    cases = []
    for n in range(count):
        label, make = makers[n % len(makers)]
        cases.append(Case(f"#{n} {label}", _write(folder, f"f{n:03d}.fbx", make())))
    return cases


def _zip_bytes() -> bytes:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("x.txt", "hello")
    return buf.getvalue()


# -- model bundles -----------------------------------------------------------------------------------

class _Marker:
    """Pickled into a bundle: loading it with pickle enabled would create the marker file."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _npy_bytes(header: dict, payload: bytes = b"") -> bytes:
    text = repr(header).encode("latin1")
    text += b" " * ((64 - (10 + len(text) + 1) % 64) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text + payload


def bundles(folder: Path, default: Path, marker: Path, rnd: random.Random) -> list[Case]:
    folder.mkdir(parents=True, exist_ok=True)
    with np.load(default, allow_pickle=False) as npz:
        good = {k: npz[k] for k in npz.files}
    meta = json.loads(good["__metadata__"].tobytes().decode("utf-8"))

    def meta_array(m):
        return np.frombuffer(m.encode() if isinstance(m, str) else json.dumps(m).encode(), dtype=np.uint8).copy()

    def with_(**changes):
        arrays = dict(good)
        for key, value in changes.items():
            key = key.replace("__", ".").replace("metadata", "__metadata__") if key != "meta" else "__metadata__"
            if value is None:
                arrays.pop(key, None)
            else:
                arrays[key] = value
        return arrays

    w0, b0 = good["motion.0.weight"], good["motion.0.bias"]
    enc_b = next(k for k in good if k.startswith("control.encoder") and k.endswith("bias"))
    made: dict = {
        "missing motion.0.bias": with_(**{"motion__0__bias": None}),
        "missing gating.0.weight": with_(**{"gating__0__weight": None}),
        "missing norm.x_std": with_(**{"norm__x_std": None}),
        "missing metadata": with_(meta=None),
        "weights bool": with_(**{"motion__0__weight": w0 > 0}),
        "weights complex64": with_(**{"motion__0__weight": w0.astype(np.complex64)}),
        "weights int32": with_(**{"motion__0__weight": (w0 * 100).astype(np.int32)}),
        "weights string dtype": with_(**{"motion__0__weight": np.full(w0.shape[:1], "abc")}),
        "weights float16 max": with_(**{"motion__1__weight": np.full(good["motion.1.weight"].shape, 65504,
                                                                      np.float16)}),
        "weights NaN": with_(**{"motion__0__weight": np.where(w0 == w0.flat[7], np.nan, w0)}),
        "weights inf": with_(**{"gating__0__bias": np.full_like(good["gating.0.bias"], np.inf)}),
        "weights 1e38": with_(**{"motion__0__bias": np.full_like(b0, 3e38)}),
        "norm std 0": with_(**{"norm__x_std": np.zeros_like(good["norm.x_std"])}),
        "norm std negative": with_(**{"norm__y_std": -good["norm.y_std"]}),
        "weight transposed": with_(**{"motion__0__weight": np.swapaxes(w0, 1, 2).copy()}),
        "weight extra dimension": with_(**{"motion__0__weight": w0[None]}),
        "bias wrong shape": with_(**{"motion__0__bias": b0[:, :-1]}),
        "control encoder bias wrong shape": with_(**{enc_b.replace(".", "__"): good[enc_b][:-1]}),
        "zero-size weight": with_(**{"gating__0__weight": np.zeros((0, 0), np.float32)}),
        "0-d weight": with_(**{"gating__0__bias": np.float32(1.0)}),
        "metadata not JSON": with_(meta=meta_array("{not json")),
        "metadata not UTF-8": with_(meta=np.frombuffer(b"\xff\xfe\xfd", dtype=np.uint8).copy()),
        "metadata a list": with_(meta=meta_array([1, 2])),
        "metadata layout a string": with_(meta=meta_array({**meta, "layout": "x"})),
        "metadata layout missing": with_(meta=meta_array({k: v for k, v in meta.items() if k != "layout"})),
        "metadata nested 100000 deep": with_(meta=meta_array('{"format": "courtside-bundle", "x": '
                                                             + "[" * 100_000 + "]" * 100_000 + "}")),
        "metadata layout nested deep": with_(meta=meta_array(json.dumps({**meta, "layout": 0}).replace(
            '"layout": 0', '"layout": ' + "[" * 50_000 + "]" * 50_000))),
        "metadata version 2": with_(meta=meta_array({**meta, "format_version": 2})),
        "metadata version '1'": with_(meta=meta_array({**meta, "format_version": "1"})),
        "metadata skeleton names a number": with_(meta=meta_array({**meta, "skeleton": {"names": 5}})),
        "metadata skeleton a string": with_(meta=meta_array({**meta, "skeleton": "x"})),
        "metadata network hidden a string": with_(meta=meta_array({**meta, "network": {"hidden": "abc"}})),
        "metadata dataset a list": with_(meta=meta_array({**meta, "dataset": [1]})),
        "metadata 2-D uint8": with_(meta=np.stack([good["__metadata__"]] * 2)),
        "metadata float array": with_(meta=good["__metadata__"].astype(np.float32)),
        "pickled object array (marker)": with_(**{"motion__0__bias": np.array([_Marker(str(marker))], dtype=object)}),
        "valid: float64 weights": with_(**{k.replace(".", "__"): v.astype(np.float64) for k, v in good.items()
                                          if k != "__metadata__"}),
        "valid: as shipped": dict(good),
    }
    cases = []
    for n, (label, arrays) in enumerate(made.items()):
        path = folder / f"b{n:02d}.npz"
        try:
            _savez(path, arrays)
        except Exception as exc:  # an input numpy itself cannot write is not a case
            print(f"probe: skipped bundle input '{label}': {exc}")
            continue
        cases.append(Case(label, str(path), valid=label.startswith("valid")))
    raw = default.read_bytes()
    files = {
        "empty file": b"",
        "text file": b"hello, not a bundle\n",
        "bare .npy renamed .npz": _npy_bytes({"descr": "<f4", "fortran_order": False, "shape": (3,)}, b"\0" * 12),
        "raw pickle renamed .npz (marker)": pickle.dumps(_Marker(str(marker))),
        "npy header declaring 3.6 TiB": _zip_member("motion.0.weight.npy", _npy_bytes(
            {"descr": "<f4", "fortran_order": False, "shape": (10 ** 12,)}, b"\0" * 64), raw),
        "npy header bad descr": _zip_member("motion.0.weight.npy", _npy_bytes(
            {"descr": "<zz", "fortran_order": False, "shape": (4,)}, b"\0" * 64), raw),
    }
    for cut in (10, 1000, len(raw) // 3, len(raw) // 2, len(raw) - 100):
        files[f"truncated to {cut} bytes"] = raw[:cut]
    for k in range(6):
        data = bytearray(raw)
        for _ in range(rnd.randint(1, 40)):
            data[rnd.randrange(len(data))] = rnd.randrange(256)
        files[f"byte flips #{k}"] = bytes(data)
    for n, (label, data) in enumerate(files.items()):
        cases.append(Case(label, _write(folder, f"r{n:02d}.npz", data)))
    return cases


def _zip_member(name: str, payload: bytes, bundle_bytes: bytes) -> bytes:
    """The bundle with one member replaced by `payload`."""
    import io

    src = zipfile.ZipFile(io.BytesIO(bundle_bytes))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as out:
        for info in src.infolist():
            out.writestr(info.filename, payload if info.filename == name else src.read(info.filename))
    return buf.getvalue()


# -- sidecars ----------------------------------------------------------------------------------------

def sidecar_texts(good: dict, rnd: random.Random, count: int) -> list[tuple[str, str, bool]]:
    """(label, text, valid) sidecars: field-level damage, then random damage to the text."""
    def w(**changes):
        return json.dumps({**good, **changes})

    def deep(depth):
        return json.dumps({**good, "labels": 0}).replace('"labels": 0', '"labels": ' + "[" * depth + "]" * depth)

    items = [
        ("unit_scale NaN", w(unit_scale=float("nan")), False),
        ("unit_scale Infinity", w(unit_scale=float("inf")), False),
        ("unit_scale 1e308", w(unit_scale=1e308), False),
        ("unit_scale 0", w(unit_scale=0), False),
        ("unit_scale -1", w(unit_scale=-1), False),
        ("unit_scale \"x\"", w(unit_scale="x"), False),
        ("unit_scale [1]", w(unit_scale=[1]), False),
        ("unit_scale true", w(unit_scale=True), False),
        ("ball \"x\"", w(ball="x"), False),
        ("ball source 5", w(ball={"source": 5}), False),
        ("ball joint 5", w(ball={"source": "joint", "joint": 5}), False),
        ("ball file outside", w(ball={"source": "file", "file": "../../../etc/passwd.csv"}), False),
        ("labels \"x\"", w(labels="x"), False),
        ("labels segments \"x\"", w(labels={"segments": "x"}), False),
        ("labels segment start > end", w(labels={"segments": [{"label": "dribble", "start": 90, "end": 3}]}), False),
        ("labels segment 1e308", w(labels={"segments": [{"label": "dribble", "start": 0, "end": 1e308}]}), False),
        ("labels segment NaN", w(labels={"segments": [{"label": "hold", "start": float("nan"), "end": 3}]}), False),
        ("labels unknown label", w(labels={"segments": [{"label": "fly", "start": 0, "end": 3}]}), False),
        ("contacts \"x\"", w(contacts="x"), False),
        ("contacts settings a list", w(contacts={"settings": [1, 2]}), False),
        ("contacts settings NaN", w(contacts={"settings": {"foot_height": float("nan")}}), False),
        ("contacts settings huge", w(contacts={"settings": {"foot_height": 1e308}}), False),
        ("contacts intervals absurd", w(contacts={"intervals": {"left_foot": [[1e308, -5]]}}), False),
        ("contacts overrides \"x\"", w(contacts={"overrides": "x"}), False),
        ("roles \"x\"", w(roles="x"), False),
        ("roles value 5", w(roles={"left_hand": 5}), False),
        ("roles unknown joint", w(roles={"left_hand": "NoSuchBone"}), False),
        ("phases \"x\"", w(phases="x"), False),
        ("source a list", w(source=[1]), False),
        ("version 99", w(version=99), False),
        ("version \"1\"", w(version="1"), False),
        ("no format", json.dumps({k: v for k, v in good.items() if k != "format"}), False),
        ("a JSON list", "[1, 2, 3]", False),
        ("nested 200000 deep", deep(200_000), False),
        ("nested 5000 deep", deep(5_000), False),
        ("empty file", "", False),
        ("10 MB of spaces", " " * 10_000_000, False),
        ("valid: as written by analyze", json.dumps(good, indent=2), True),
        ("valid: minimal", json.dumps({"format": "courtside-sidecar", "version": 1}), True),
    ]
    text = json.dumps(good, indent=2)
    for k in range(count):
        if k % 2:
            cut = rnd.randrange(1, len(text))
            items.append((f"truncated #{k}", text[:cut], False))
        else:
            data = bytearray(text.encode())
            for _ in range(rnd.randint(1, 6)):
                data[rnd.randrange(len(data))] = rnd.randrange(32, 127)
            items.append((f"byte flips #{k}", data.decode("latin-1"), None))  # may still be valid
    return items


# -- hostile preset names ---------------------------------------------------------------------------

def hostile_names(absolute_target: Path) -> list[str]:
    return ["..", "../../escaped", "../up_one", str(absolute_target / "abs_escaped"), "a/b", "a\\b",
            "..\\..\\escaped_bs", "x\x00y", "\x00", "", " ", ".", ".hidden", "~/home_escape", "a" * 300,
            "name\nnewline", "*?<>|:", "CON", "ok_name"]


def control_preset(name: str) -> str:
    return json.dumps({"name": name, "duration": 0.4, "keys": [{"time": 0.0, "move_x": 0.3},
                                                                {"time": 0.4, "move_x": 0.6}]})


def style_preset(name: str) -> str:
    return json.dumps({"name": name, "seed": 3, "amplitude": 0.4})
