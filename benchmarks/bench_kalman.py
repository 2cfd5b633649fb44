"""Kalman filter and RTS smoother throughput on a one-hour 1 kHz log, against the ``implicit`` observers.

Samples per second of one pass of each method over the same signals, and the
ratio to the sliding-mode ``implicit`` method timed in the same run (the
ratio is what to read on a shared, noisy machine).  The Kalman passes are
timed with their noise levels fixed (derived once, beforehand); the time of
that derivation (sensor noise from the log, process noise by maximum
likelihood) is reported on its own, since it does not grow with the log
beyond its excerpts.  The same hour with its three inputs as CAN messages
(every 10 ms, 0.4, 3.4 and 7.4 ms after the log's instants: between them)
times the passes over inputs on their own clocks, their estimates at the
log's 3.6 M instants (``own clocks`` rows, samples per second of those
instants).  Run from the repository root::

    python -m benchmarks.bench_kalman [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from benchmarks.common import hour_log, machine


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from epslog.io import read_log
    from epslog.observers import run_observers
    from epslog.observers.kalman import resolve_noise, run_kalman
    from epslog.params import default_params

    path = hour_log()
    log = read_log(path)
    params = default_params()
    sig = (log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"])
    n = len(log)
    small = tuple(s[:2000] for s in sig)
    # load (or compile) every kernel before timing
    run_observers(*small, params, method="implicit")
    noise = resolve_noise(*small, params)
    run_kalman(*small, params, noise=noise)
    run_kalman(*small, params, noise=noise, smoother=True)

    t0 = time.perf_counter()
    noise = resolve_noise(*sig, params, restarts=log.restarts)
    derive_s = time.perf_counter() - t0

    def kalman(smoother):
        return run_kalman(*sig, params, noise=noise, smoother=smoother, restarts=log.restarts)

    info = kalman(False).stats
    recorded = can_messages(sig)
    from epslog.observers.kalman_events import clock_noise, run_kalman_clocks

    clock = clock_noise(*sig, params, recorded=recorded, restarts=log.restarts)
    run_kalman_clocks(*small, params, noise=clock, recorded={k: (t[:200], v[:200]) for k, (t, v) in recorded.items()})

    def on_clocks(smoother):
        return run_kalman_clocks(*sig, params, noise=clock, recorded=recorded, smoother=smoother,
                                 restarts=log.restarts)  # fmt: skip

    timings = interleaved({
        "implicit": lambda: run_observers(*sig, params, method="implicit", restarts=log.restarts),
        "kalman": lambda: kalman(False),
        "smoother": lambda: kalman(True),
        "kalman, own clocks": lambda: on_clocks(False),
        "smoother, own clocks": lambda: on_clocks(True),
    }, args.repeat)  # fmt: skip
    rows = [
        {"method": m, "seconds": s, "samples_per_s": n / s, "ratio_to_implicit": timings["implicit"] / s}
        for m, s in timings.items()
    ]
    result = {
        "benchmark": "kalman", "machine": machine(), "log": str(path), "samples": n, "repeat": args.repeat,
        "rows": rows, "noise_derivation_s": derive_s, "full_steps": info.full_steps,
        "exact_discretizations": info.exact_discretizations, "noise": {
            k: getattr(noise, k) for k in ("wheel_velocity_noise", "torque_noise", "motor_torque_noise",
                                           "driver_torque_q", "rack_force_q")},
    }  # fmt: skip
    print(f"Kalman methods on a one-hour 1 kHz log ({n} samples), median of {args.repeat} ({machine()})")
    print(f"{'method':21} {'time [s]':>9} {'Msamples/s':>11} {'speed / implicit':>17}")
    for r in rows:
        print(f"{r['method']:21} {r['seconds']:9.3f} {r['samples_per_s'] / 1e6:11.2f} {r['ratio_to_implicit']:17.2f}")
    for kind in ("kalman", "smoother"):
        print(f"{kind} on the inputs' own clocks: {timings[kind + ', own clocks'] / timings[kind]:.2f} times the time "
              "of the same pass on the log's one clock")  # fmt: skip
    print(f"noise levels derived from the log (sensor noise + likelihood fit) once: {derive_s:.2f} s")
    print(f"full covariance recursion on {info.full_steps} of {n} samples "
          f"({100 * info.full_steps / n:.2f} %), {info.exact_discretizations} off-nominal discretizations")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


def interleaved(fns: dict, repeat: int) -> dict[str, float]:
    """The median wall time of each of ``fns`` [s], timed in ``repeat`` rounds of one call each (so that a load
    that comes and goes on a shared machine weighs on all alike)."""
    import statistics

    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def can_messages(sig) -> dict:
    """The three inputs of ``sig`` (time and signals) as CAN messages: every 10 ms, between the log's instants."""
    import numpy as np

    t = sig[0]
    out = {}
    for i, (name, phase) in enumerate(zip(("wheel_velocity", "torsion_bar_torque", "motor_torque"), (0, 3, 7))):
        k = np.arange(phase, t.size - 1, 10)
        out[name] = (t[k] + 4e-4, sig[1 + i][k])
    return out


if __name__ == "__main__":
    main()
