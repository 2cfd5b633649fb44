"""End to end: ``epslog estimate`` on a one-hour 1 kHz Parquet log to Parquet, time and peak memory.

Time is compared with a plain script that only reads the same four columns
with pyarrow and writes four float64 columns back (the floor any tool has to
pay); memory with the decoded size of the input columns, over the peak of the
same command on a 100-sample log (the interpreter and its libraries).  Each
run is a fresh process; medians.  Run from the repository root::

    python -m benchmarks.bench_e2e [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import CACHE, epslog_argv, hour_log, machine

COLUMNS = ["time", "wheel_velocity", "torsion_bar_torque", "motor_torque"]
BASELINE = f"""
import sys
import pyarrow as pa, pyarrow.parquet as pq
t = pq.read_table(sys.argv[1], columns={COLUMNS!r})
pq.write_table(pa.table({{n: t[n] for n in {COLUMNS!r}}}), sys.argv[2])
"""


#: Runs the command given as its arguments and prints its wall time [s] and peak resident memory [KiB].  Linux
#: records in a process's peak the peak of the process it was forked from (the address space it had until its
#: exec), so that a command started straight from this one would report this process's size where its own is
#: smaller (the interpreter alone); started from this small launcher, it reports its own.
LAUNCHER = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
print(time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(code)
"""


def run_measured(argv: list[str]) -> tuple[float, float]:
    """Wall time [s] and peak resident memory [bytes] of one run of ``argv``."""
    proc = subprocess.run([sys.executable, "-S", "-c", LAUNCHER, *argv], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{argv} failed with exit code {proc.returncode}")
    wall, peak_kib = proc.stdout.split()
    return float(wall), float(peak_kib) * 1024.0  # ru_maxrss is in KiB on Linux


def median(values):
    values = sorted(values)
    return values[len(values) // 2]


def tiny_log() -> Path:
    path = CACHE / "tiny_paper.parquet"
    if not path.exists():
        from epslog.sim.files import simulate_file

        simulate_file(path, scenario="paper", seed=1, duration=0.099)
    return path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    log, tiny = hour_log(), tiny_log()
    import pyarrow.parquet as pq

    rows = pq.ParquetFile(log).metadata.num_rows
    decoded = rows * len(COLUMNS) * 8
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "out.parquet")
        script = Path(tmp) / "baseline.py"
        script.write_text(BASELINE)
        base, est, est_mem, tiny_mem = [], [], [], []
        run_measured(epslog_argv("estimate", str(tiny), "-o", out))  # numba cache, page cache
        for _ in range(args.repeat):  # interleaved, so that load on the machine hits both alike
            base.append(run_measured([sys.executable, str(script), str(log), out])[0])
            wall, mem = run_measured(epslog_argv("estimate", str(log), "-o", out))
            est.append(wall)
            est_mem.append(mem)
            tiny_mem.append(run_measured(epslog_argv("estimate", str(tiny), "-o", out))[1])
    b, e = median(base), median(est)
    peak, floor = median(est_mem), median(tiny_mem)
    result = {
        "benchmark": "e2e", "machine": machine(), "rows": rows, "repeat": args.repeat,
        "baseline_read_write_s": b, "estimate_s": e, "time_ratio": e / b,
        "decoded_input_bytes": decoded, "peak_rss_bytes": peak, "interpreter_rss_bytes": floor,
        "memory_ratio": (peak - floor) / decoded,
    }  # fmt: skip
    print(f"end to end on a one-hour 1 kHz Parquet log ({rows} rows), median of {args.repeat} ({machine()})")
    print(f"  read 4 columns + write 4 columns (pyarrow)  {b:6.2f} s")
    print(f"  epslog estimate -o out.parquet               {e:6.2f} s   ratio {e / b:.2f} (target <= 1.5)")
    print(f"  peak memory {peak / 2**20:.0f} MiB, of which interpreter and libraries {floor / 2**20:.0f} MiB; "
          f"decoded input {decoded / 2**20:.0f} MiB; (peak - interpreter) / input = {(peak - floor) / decoded:.2f} "
          "(target <= 2)")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
