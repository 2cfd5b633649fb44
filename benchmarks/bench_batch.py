"""``epslog batch`` over 20 simulated logs: ``--jobs 2`` against ``--jobs 1``.

Run from the repository root::

    python -m benchmarks.bench_batch [--logs 20] [--duration 60] [--repeat 5]

The logs (the three scenarios in turn, one seed each) are simulated once into
``benchmarks/.cache/`` and reused.  Each configuration runs the real command
line in a fresh interpreter (start-up, worker start-up and report included),
alternating ``--jobs 1`` and ``--jobs 2``; the script prints the medians and
their ratio, and writes them as JSON to ``benchmarks/results/bench_batch.json``.
Both also run on two of the logs, so that the fixed cost (interpreter,
imports, worker start-up) can be told from the per-log work: the marginal
time per log is ``(T(20 logs) - T(2 logs)) / 18``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from .common import CACHE, ROOT, epslog_argv, machine

SCENARIOS = ("paper", "parking", "lane_change")


def make_logs(count: int, duration: float) -> Path:
    """``count`` simulated logs of ``duration`` seconds in a cache folder (made once)."""
    from epslog.sim.files import simulate_file

    folder = CACHE / f"batch_{count}x{duration:g}s"
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        path = folder / f"log{i:02d}_{SCENARIOS[i % 3]}.parquet"
        if not path.exists():
            simulate_file(path, scenario=SCENARIOS[i % 3], seed=i, duration=duration)
    return folder


def run_once(paths: list[Path], jobs: int, report: Path) -> float:
    """Wall time [s] of one ``epslog batch`` run; it must succeed (exit code 0)."""
    env = {**os.environ, "CI": "1"}  # no progress bar
    t0 = time.perf_counter()
    subprocess.run(epslog_argv("batch", *map(str, paths), "--report", str(report), "--jobs", str(jobs)),
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=ROOT)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=60.0, help="length of each log [s]")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "bench_batch.json")
    args = ap.parse_args()
    if args.logs < 3:
        ap.error("--logs must be at least 3")

    folder = make_logs(args.logs, args.duration)
    paths = sorted(folder.glob("*.parquet"))[: args.logs]
    small = paths[:2]  # start-up and two logs: what is not per-log work
    times: dict[int, list[float]] = {1: [], 2: []}
    small_times: dict[int, list[float]] = {1: [], 2: []}
    per_log: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        for _ in range(args.repeat):
            for jobs in (1, 2):
                times[jobs].append(run_once(paths, jobs, report))
                data = json.loads(report.read_text())
                assert data["counts"]["passed"] == args.logs and data["jobs"] == jobs, data["counts"]
                per_log[jobs].append(statistics.median(entry["seconds"] for entry in data["logs"]))
                small_times[jobs].append(run_once(small, jobs, report))
    med = {j: statistics.median(v) for j, v in times.items()}
    med_small = {j: statistics.median(v) for j, v in small_times.items()}
    work = {j: statistics.median(v) for j, v in per_log.items()}
    marginal = {j: (med[j] - med_small[j]) / (args.logs - len(small)) for j in med}
    ratio = med[1] / med[2]
    marginal_ratio = marginal[1] / marginal[2]
    print(f"epslog batch, {args.logs} logs of {args.duration:g} s at 1 kHz, {args.repeat} runs each; {machine()}")
    print(f"{'jobs':>4}  {'median wall [s]':>15}  {'runs [s]':<24}  {'2 logs [s]':>10}  "
          f"{'marginal per log [s]':>20}  {'validate per log [s]':>20}")  # fmt: skip
    for j in (1, 2):
        runs = ", ".join(f"{t:.2f}" for t in times[j])
        print(f"{j:>4}  {med[j]:>15.3f}  {runs:<24}  {med_small[j]:>10.3f}  {marginal[j]:>20.4f}  {work[j]:>20.4f}")
    print(f"speed-up of --jobs 2 over --jobs 1: {ratio:.2f}x in wall time (interpreter, worker start-up and "
          f"report included), {marginal_ratio:.2f}x in marginal time per log (wall time of {args.logs} logs "
          f"less that of 2, over {args.logs - 2})")  # fmt: skip
    out = args.json
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "benchmark": "bench_batch",
        "machine": machine(),
        "logs": args.logs,
        "duration_s": args.duration,
        "repeat": args.repeat,
        "wall_s": {str(j): times[j] for j in times},
        "median_wall_s": {str(j): med[j] for j in med},
        "median_wall_2_logs_s": {str(j): med_small[j] for j in med_small},
        "marginal_per_log_s": {str(j): marginal[j] for j in marginal},
        "median_validate_per_log_s": {str(j): work[j] for j in work},
        "speedup_wall": ratio,
        "speedup_marginal": marginal_ratio,
    }
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
