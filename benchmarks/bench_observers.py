"""Observer throughput: samples per second of one pass of A, B and C, per method.

Compared with the plain-Python step of ``tests/reference_observers.py`` in
the same run (the ratio is what to read on a shared, noisy machine).  Run from
the repository root::

    python -m benchmarks.bench_observers [--samples N] [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from reference_observers import reference_run  # noqa: E402

from benchmarks.common import median_time  # noqa: E402
from epslog.observers import observer_gains, run_observers  # noqa: E402
from epslog.observers.run import kernel_source  # noqa: E402
from epslog.params import default_params  # noqa: E402


def signals(n: int, rng: np.random.Generator):
    """Irregularly sampled 1 kHz signals of EPS-like size."""
    t = np.cumsum(np.full(n, 1e-3) + rng.normal(0, 1e-5, n))
    y1 = np.sin(2 * np.pi * 0.5 * t) + rng.normal(0, 0.002, n)
    y2 = 2.0 * np.sin(2 * np.pi * 0.5 * t + 0.3) + rng.normal(0, 0.005, n)
    tm = 0.3 * np.sin(2 * np.pi * 0.5 * t + 0.5)
    return t, y1, y2, tm


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3_600_000, help="samples per compiled pass (one hour at 1 kHz)")
    ap.add_argument("--python-samples", type=int, default=50_000, help="samples per plain-Python pass")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    params = default_params()
    rng = np.random.default_rng(0)
    t, y1, y2, tm = signals(args.samples, rng)
    m = args.python_samples
    lists = [a[:m].tolist() for a in (t, y1, y2, tm)]
    gains = observer_gains(params)
    rows = []
    for method in ("implicit", "euler"):
        run_observers(t[:100], y1[:100], y2[:100], tm[:100], params, method=method)  # load or compile
        compiled = median_time(lambda: run_observers(t, y1, y2, tm, params, method=method), args.repeat)
        plain = median_time(lambda: reference_run(*lists, params, gains, method), max(3, args.repeat // 2))
        rows.append(
            {
                "method": method,
                "kernel": kernel_source(method),
                "compiled_samples_per_s": args.samples / compiled,
                "python_samples_per_s": m / plain,
                "ratio": (args.samples / compiled) / (m / plain),
            }
        )
    result = {"benchmark": "observers", "machine": platform.platform(), "python": platform.python_version(),
              "samples": args.samples, "repeat": args.repeat, "rows": rows}  # fmt: skip
    print(f"observer throughput, one pass of A+B+C, median of {args.repeat} ({platform.machine()}, 1 core)")
    print(f"{'method':10} {'kernel':14} {'compiled [Msamples/s]':>22} {'plain Python [ksamples/s]':>26} {'ratio':>8}")
    for r in rows:
        print(f"{r['method']:10} {r['kernel']:14} {r['compiled_samples_per_s'] / 1e6:22.1f} "
              f"{r['python_samples_per_s'] / 1e3:26.1f} {r['ratio']:8.0f}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
