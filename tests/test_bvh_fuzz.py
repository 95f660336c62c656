"""Fuzz: thousands of mutated BVH files never crash the reader or the clip pipeline.

Each file either loads or raises CourtsideError (the user-facing error); any other exception or
a warning-free NaN in the result is a bug.
"""
import random

import numpy as np
import pytest

from addon.core.bvh import parse_bvh
from addon.core.clip import clip_from_bvh
from addon.core.errors import CourtsideError
from addon.core.library import prepare_clip

JUNK = ["nan", "inf", "-1e999", "1e308", "{", "}", "JOINT", "ROOT X", "End Site", "OFFSET", "CHANNELS 9",
        "Xrotation", "MOTION", "Frames: -3", "Frame Time: 0", "0x1F", "", "\x00", "é", "9" * 400, "-0", "1_0"]


def mutate(text: str, rnd: random.Random) -> bytes:
    lines = text.split("\n")
    for _ in range(rnd.randint(1, 4)):
        op = rnd.randrange(8)
        i = rnd.randrange(len(lines))
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[rnd.randrange(len(lines))])
        elif op == 2:
            j = rnd.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 3:
            tokens = lines[i].split() or [""]
            tokens[rnd.randrange(len(tokens))] = rnd.choice(JUNK)
            lines[i] = " ".join(tokens)
        elif op == 4:
            lines = lines[: max(1, i)]
        elif op == 5:
            tokens = lines[i].split()
            if tokens:
                del tokens[rnd.randrange(len(tokens))]
            lines[i] = "\t".join(tokens)
        elif op == 6:
            lines[i] = lines[i] + " " + rnd.choice(JUNK)
        else:
            lines[i] = lines[i].replace(rnd.choice("0123456789"), rnd.choice(JUNK[:6]))
    data = bytearray("\n".join(lines).encode("utf-8", "surrogatepass"))
    if rnd.random() < 0.15 and data:  # raw byte damage
        for _ in range(rnd.randint(1, 8)):
            data[rnd.randrange(len(data))] = rnd.randrange(256)
    return bytes(data)


@pytest.fixture(scope="module")
def base_text(cmu):
    lines = (cmu / "06_14.bvh").read_text().split("\n")
    start = next(i for i, l in enumerate(lines) if l.startswith("Frame Time"))
    head = lines[: start + 1]
    head[start - 1] = "Frames: 40"
    return "\n".join(head + lines[start + 1 : start + 41]) + "\n"


def test_two_thousand_mutations_fail_cleanly(base_text):
    rnd = random.Random(20201213)
    outcomes = {"loaded": 0, "rejected": 0}
    for n in range(2000):
        data = mutate(base_text, rnd)
        try:
            clip = prepare_clip(clip_from_bvh(parse_bvh(data, f"mutant_{n}.bvh")))
        except CourtsideError as exc:
            assert exc.path == f"mutant_{n}.bvh"
            outcomes["rejected"] += 1
            continue
        except Exception as exc:  # noqa: BLE001 - any other exception is the bug under test
            pytest.fail(f"mutant {n} raised {type(exc).__name__}: {exc}\n--- file ---\n{data[:2000]!r}")
        assert np.isfinite(clip.rotations).all() and np.isfinite(clip.translations).all(), f"mutant {n}"
        outcomes["loaded"] += 1
    # Both paths must be exercised for the test to mean anything.
    assert outcomes["loaded"] > 100 and outcomes["rejected"] > 100, outcomes
