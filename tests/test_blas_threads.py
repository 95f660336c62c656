"""core.blas_threads: numpy's OpenBLAS thread count through its C API, and the runtime's use of it.

Real library calls only: the count read back is OpenBLAS's own, the library is the one mapped into
this process, and the network gives the same output on one and two threads. No timing here (that
is benchmarks/bench_runtime.py)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core import blas_threads  # noqa: E402
from addon.core.runtime import network  # noqa: E402
from addon.core.bundle import Bundle  # noqa: E402
from addon.core.runtime.network import Runtime  # noqa: E402
from addon.core.features import FeatureLayout  # noqa: E402

DEFAULT_MODEL = REPO / "presets" / "models" / "default.npz"


def _numpy_uses_openblas() -> bool:
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    except Exception:  # older numpy: no dict mode
        return False
    return "openblas" in str(blas.get("name", "")).lower()


@pytest.fixture()
def restore_threads():
    before = blas_threads.get_threads()
    yield before
    if before is not None:
        blas_threads.set_threads(before)


def test_finds_numpys_openblas_and_it_is_the_loaded_one():
    path = blas_threads.library()
    if path is None:
        assert not _numpy_uses_openblas(), "numpy is built with OpenBLAS but its library was not found"
        pytest.skip("numpy's BLAS is not an OpenBLAS")
    assert "openblas" in Path(path).name.lower()
    if Path("/proc/self/maps").exists():  # the library controlled is the one numpy runs on
        mapped = {line.split(None, 5)[-1].strip() for line in open("/proc/self/maps") if "/" in line}
        assert path in mapped


def test_thread_count_reads_back(restore_threads):
    if restore_threads is None:
        pytest.skip("no OpenBLAS to control")
    assert restore_threads >= 1
    assert blas_threads.set_threads(1) == restore_threads
    assert blas_threads.get_threads() == 1
    assert blas_threads.set_threads(2) == 1
    assert blas_threads.get_threads() == 2
    assert blas_threads.set_threads(None) == 2 and blas_threads.get_threads() == 2
    with pytest.raises(ValueError, match="at least 1"):
        blas_threads.set_threads(0)
    assert blas_threads.get_threads() == 2


def test_limited_restores_also_after_an_error(restore_threads):
    if restore_threads is None:
        pytest.skip("no OpenBLAS to control")
    blas_threads.set_threads(2)
    with blas_threads.limited(1) as inside:
        assert inside == 1 and blas_threads.get_threads() == 1
    assert blas_threads.get_threads() == 2
    with pytest.raises(RuntimeError):
        with blas_threads.limited(1):
            raise RuntimeError("boom")
    assert blas_threads.get_threads() == 2
    with blas_threads.limited(None) as inside:  # None leaves the count alone
        assert inside == 2
    with blas_threads.runtime() as inside:
        assert inside == blas_threads.RUNTIME_THREADS == 1
    assert blas_threads.get_threads() == 2


def _random_bundle(seed=0) -> Bundle:
    layout = FeatureLayout(tuple(f"bone{i}" for i in range(6)))
    rng = np.random.default_rng(seed)
    weights = {}
    for prefix, sizes, stacked in (("gating", (layout.gating_size, 32, 32, 4), False),
                                   ("motion", (layout.input_size, 96, 96, layout.output_size), True)):
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            shape = (4, a, b) if stacked else (a, b)
            weights[f"{prefix}.{i}.weight"] = rng.normal(0, 1 / np.sqrt(a), shape).astype(np.float32)
            weights[f"{prefix}.{i}.bias"] = rng.normal(0, 0.1, shape[:-2] + (b,)).astype(np.float32)
    for name, size in (("x", layout.input_size), ("g", layout.gating_size), ("y", layout.output_size)):
        weights[f"norm.{name}_mean"] = np.zeros(size, np.float32)
        weights[f"norm.{name}_std"] = np.ones(size, np.float32)
    return Bundle(Path("random"), weights, {"layout": layout.to_json()}, layout, "float32")


def _reference(bundle: Bundle, x, g):
    """The mixture of experts in float64, written out independently of both runtimes."""
    elu = lambda v: np.where(v > 0, v, np.expm1(np.minimum(v, 0)))  # noqa: E731
    h = g.astype(np.float64)
    gating = bundle.layers("gating")
    for i, (w, b) in enumerate(gating):
        h = h @ w.astype(np.float64) + b
        if i < len(gating) - 1:
            h = elu(h)
    e = np.exp(h - h.max(axis=1, keepdims=True))
    mix = e / e.sum(axis=1, keepdims=True)  # (B, K)
    y = x.astype(np.float64)
    motion = bundle.layers("motion")
    for i, (w, b) in enumerate(motion):
        y = np.einsum("bk,kio,bi->bo", mix, w.astype(np.float64), y) + mix @ b
        if i < len(motion) - 1:
            y = elu(y)
    return y


@pytest.mark.parametrize("batch", [1, 10])
def test_network_output_is_the_same_on_one_and_two_threads(restore_threads, batch):
    if restore_threads is None:
        pytest.skip("no OpenBLAS to control")
    bundle = _random_bundle()
    runtime = Runtime(bundle)
    rng = np.random.default_rng(batch)
    x = rng.normal(size=(batch, bundle.layout.input_size)).astype(np.float32)
    g = rng.normal(size=(batch, bundle.layout.gating_size)).astype(np.float32)
    outputs = {}
    for threads in (1, 2):
        with blas_threads.limited(threads):
            outputs[threads] = (runtime.forward(x, g).copy(), network.forward(bundle, x, g).copy())
    np.testing.assert_allclose(outputs[1][0], outputs[2][0], rtol=0, atol=1e-5)
    np.testing.assert_allclose(outputs[1][1], outputs[2][1], rtol=0, atol=1e-5)
    expected = _reference(bundle, x, g)
    assert expected.shape == outputs[1][0].shape
    np.testing.assert_allclose(outputs[1][0], expected, rtol=0, atol=1e-4)


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="presets/models/default.npz missing")
def test_synthesis_runs_on_the_runtime_thread_count_and_restores(restore_threads):
    if restore_threads is None:
        pytest.skip("no OpenBLAS to control")
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.synthesis import synthesize

    blas_threads.set_threads(2)
    seen = []
    synthesize(load_bundle(DEFAULT_MODEL), load_control_preset("dribble_forward"), 2.0,
               progress=lambda done, total: seen.append(blas_threads.get_threads()))
    assert seen and set(seen) == {blas_threads.RUNTIME_THREADS}
    assert blas_threads.get_threads() == 2
