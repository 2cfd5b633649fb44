"""Peak memory and time of ``epslog validate`` (each method) and of a batch worker on 1 h and 6 h logs at 1 kHz.

The 6 h log is the cached one-hour log (the paper scenario repeated) tiled
six times, its time shifted, written in row groups of 131,072 rows and
cached beside it (about 1 GB; not in CI).  Each run is a fresh process whose
peak resident memory comes from ``wait4``'s ``ru_maxrss``; figures are
medians of ``--repeat`` runs.  Run from the repository root::

    python -m benchmarks.bench_memory [--repeat R] [--methods implicit,kalman,smoother] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from benchmarks.bench_e2e import run_measured
from benchmarks.common import CACHE, HOUR, epslog_argv, hour_log, machine


def tiled_log(hours: int) -> Path:
    """The one-hour log tiled ``hours`` times, cached."""
    if hours == 1:
        return hour_log()
    path = CACHE / f"tiled_paper_{hours}h.parquet"
    if path.exists():
        return path
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    hour = pq.read_table(hour_log())
    step = float(hour["time"][1].as_py() - hour["time"][0].as_py())
    tmp = path.with_suffix(".tmp")
    with pq.ParquetWriter(tmp, hour.schema) as writer:
        for k in range(hours):
            shift = k * (HOUR + step)  # the next hour starts one step after the last sample
            part = hour.set_column(0, "time", pc.add(hour["time"], pa.scalar(shift)))
            writer.write_table(part, row_group_size=131_072)
    tmp.rename(path)
    return path


def measure(argv: list[str], repeat: int) -> tuple[float, float]:
    runs = [run_measured(argv) for _ in range(repeat)]
    return statistics.median(w for w, _ in runs), statistics.median(m for _, m in runs)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--methods", default="implicit,kalman,smoother")
    ap.add_argument("--hours", default="1,6")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    rows = []
    for hours in [int(h) for h in args.hours.split(",")]:
        log = tiled_log(hours)
        for method in args.methods.split(","):
            wall, peak = measure(epslog_argv("validate", str(log), "--method", method), args.repeat)
            rows.append({"command": f"validate --method {method}", "hours": hours, "wall_s": wall, "peak_bytes": peak})
            print(f"{hours} h validate --method {method}: {wall:.2f} s, peak {peak / 1e6:.0f} MB", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            report = str(Path(tmp) / "r.json")
            wall, peak = measure(epslog_argv("batch", str(log), "--jobs", "1", "--report", report), args.repeat)
        rows.append({"command": "batch --jobs 1 (one worker)", "hours": hours, "wall_s": wall, "peak_bytes": peak})
        print(f"{hours} h batch --jobs 1: {wall:.2f} s, peak {peak / 1e6:.0f} MB", flush=True)
    out = {"machine": machine(), "rows": rows}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
