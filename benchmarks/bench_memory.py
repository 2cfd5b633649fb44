"""Peak memory and time of ``epslog validate`` (each method) and of a batch worker on 1 h and 6 h logs at 1 kHz.

The baseline is ``epslog estimate -o`` of the same log (the observers
alone, their estimates written to Parquet), run in the same rounds: each round runs every command
once, one after the other, so that load on the machine hits all alike;
``validate`` of a long log reads the log, runs the observers, builds the
references and computes every metric, and its ratio to ``estimate`` is what
the references and metrics cost.

The 6 h log is the cached one-hour log (the paper scenario repeated) tiled
six times, its time shifted, written in row groups of 131,072 rows and
cached beside it (about 1 GB; not in CI).  Each run is a fresh process whose
peak resident memory is its ``ru_maxrss`` (:func:`benchmarks.bench_e2e.run_measured`); figures are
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


def measure_rounds(commands: dict[str, list[str]], repeat: int) -> dict[str, tuple[float, float]]:
    """Median wall time [s] and peak memory [bytes] of each command, over ``repeat`` rounds of all of them."""
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
    for _ in range(repeat):
        for name, argv in commands.items():
            runs[name].append(run_measured(argv))
    return {name: (statistics.median(w for w, _ in r), statistics.median(m for _, m in r)) for name, r in runs.items()}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="implicit,kalman,smoother")
    ap.add_argument("--hours", default="1,6")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    rows = []
    for hours in [int(h) for h in args.hours.split(",")]:
        log = str(tiled_log(hours))
        with tempfile.TemporaryDirectory() as tmp:
            commands = {"estimate": epslog_argv("estimate", log, "-o", str(Path(tmp) / "e.parquet"))}
            commands |= {f"validate --method {m}": epslog_argv("validate", log, "--method", m)
                         for m in args.methods.split(",")}  # fmt: skip
            commands["batch --jobs 1 (one worker)"] = epslog_argv("batch", log, "--jobs", "1", "--report",
                                                                  str(Path(tmp) / "r.json"))  # fmt: skip
            measured = measure_rounds(commands, args.repeat)
        base = measured["estimate"][0]
        for name, (wall, peak) in measured.items():
            rows.append({"command": name, "hours": hours, "wall_s": wall, "peak_bytes": peak,
                         "ratio_to_estimate": wall / base})  # fmt: skip
            print(f"{hours} h {name}: {wall:.2f} s = {wall / base:.2f} x estimate, peak {peak / 1e6:.0f} MB",
                  flush=True)  # fmt: skip
    out = {"machine": machine(), "rows": rows}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
