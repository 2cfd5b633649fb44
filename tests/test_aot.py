"""The observer kernels compiled at install: the same estimates as numba's JIT, bit for bit, and a stale build is never used."""

from __future__ import annotations

import numpy as np
import pytest

from epslog.observers import aot, run_observers
from epslog.observers.gains import observer_gains
from epslog.observers.kernels import KERNELS
from epslog.observers.layout import KERNEL_METHODS, new_state, pack_constants


def _random_signals(n: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))  # an irregular clock
    y1 = np.sin(2 * np.pi * 0.7 * t) + 0.05 * rng.normal(size=n)
    y2 = 3.0 * np.cos(2 * np.pi * 0.4 * t) + 0.1 * rng.normal(size=n)
    tm = 2.0 * np.sin(2 * np.pi * 1.1 * t + 0.3)
    return t, y1, y2, tm


@pytest.mark.parametrize("method", KERNEL_METHODS)
def test_ahead_of_time_kernels_equal_the_jit_bit_for_bit(method, params):
    compiled = aot.load(method)
    assert compiled is not None, "the install builds epslog.observers._kernels_aot (python -m pip install -e .)"
    t, y1, y2, tm = _random_signals(5000, seed=len(method))
    c = pack_constants(params, observer_gains(params))
    results = []
    for kernel in (compiled, KERNELS[method]):
        s = new_state()
        out = np.empty((4, t.size))
        for a, b in ((0, 1234), (1234, 1235), (1235, t.size)):  # the state carried across calls too
            kernel(t[a:b], y1[a:b], y2[a:b], tm[a:b], c, s, out[0, a:b], out[1, a:b], out[2, a:b], out[3, a:b])
        results.append((out, s))
    (aot_out, aot_state), (jit_out, jit_state) = results
    np.testing.assert_array_equal(aot_out, jit_out)
    np.testing.assert_array_equal(aot_state, jit_state)
    assert np.all(np.isfinite(aot_out))


def test_a_stale_build_is_not_used(monkeypatch, params):
    """A checkout whose kernels changed after the install: the JIT runs them, and a warning says how to rebuild."""
    t, y1, y2, tm = _random_signals(800, seed=3)
    fresh = run_observers(t, y1, y2, tm, params)
    monkeypatch.setattr(aot, "source_digest", lambda: 12345)
    with pytest.warns(RuntimeWarning, match="another version of epslog/observers/ .kernels.py"):
        assert aot.load("implicit") is None
    with pytest.warns(RuntimeWarning):
        stale = run_observers(t, y1, y2, tm, params)
    np.testing.assert_array_equal(stale.driver_torque, fresh.driver_torque)


def test_the_compiled_kernels_release_the_gil(params):
    """While a long log's block is estimated in one thread, Python runs in another (the metrics of the block
    before): the kernel built at install lets go of the GIL as the JIT's nogil kernels do."""
    import sys
    import threading

    kernel = aot.load("implicit")
    n = 2_000_000
    t = np.arange(n) * 1e-3
    y = np.sin(t)
    c = pack_constants(params, observer_gains(params))
    out = np.empty((4, n))
    started, count = threading.Event(), [0]

    def run():
        started.set()
        kernel(t, y, y, y, c, new_state(), out[0], out[1], out[2], out[3])

    # a long switch interval: a thread that holds the GIL keeps it until it is done
    interval = sys.getswitchinterval()
    sys.setswitchinterval(2.0)
    try:
        worker = threading.Thread(target=run)
        worker.start()
        started.wait()
        while worker.is_alive():
            count[0] += 1
        worker.join()
    finally:
        sys.setswitchinterval(interval)
    assert count[0] > 1000  # counted while the kernel ran (about 0 with the GIL held throughout)
