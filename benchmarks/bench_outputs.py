"""Time, peak memory and size of ``epslog estimate -o`` to each output format on a log of ``--hours`` at 1 kHz.

The baseline is ``estimate -o e.parquet`` of the same log in the same round
(each round runs every command once, one after the other, so that load on
the machine hits all alike); the other rows are each output format, and
``--with-inputs`` to those given by ``--with-inputs``.  The log is the cached
one-hour log (:func:`benchmarks.common.hour_log`), tiled as
:mod:`benchmarks.bench_memory` does for more hours.  Each run is a fresh
process whose peak resident memory is its ``ru_maxrss``; figures are medians
of ``--repeat`` runs.  Run from the repository root::

    python -m benchmarks.bench_outputs [--hours H] [--repeat R] [--formats .csv,.mf4,.mcap] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from benchmarks.bench_memory import measure_rounds, tiled_log
from benchmarks.common import epslog_argv, machine


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--formats", default=".csv,.mf4,.mcap")
    ap.add_argument("--with-inputs", default=".parquet,.mf4", help="formats also run with --with-inputs")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    log = str(tiled_log(args.hours))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        outs = {"parquet": (Path(tmp) / "e.parquet", ())}
        outs |= {s.lstrip("."): (Path(tmp) / f"e{s}", ()) for s in args.formats.split(",") if s}
        outs |= {f"{s.lstrip('.')} --with-inputs": (Path(tmp) / f"i{s}", ("--with-inputs",))
                 for s in args.with_inputs.split(",") if s}  # fmt: skip
        commands = {name: epslog_argv("estimate", log, "-o", str(path), *extra) for name, (path, extra) in outs.items()}
        measured = measure_rounds(commands, args.repeat)
        base = measured["parquet"][0]
        for name, (wall, peak) in measured.items():
            size = outs[name][0].stat().st_size
            rows.append({"output": name, "hours": args.hours, "wall_s": wall, "peak_bytes": peak, "bytes": size,
                         "ratio_to_parquet": wall / base})  # fmt: skip
            print(f"{args.hours} h -o {name}: {wall:.2f} s = {wall / base:.2f} x parquet, peak {peak / 1e6:.0f} MB, "
                  f"file {size / 1e6:.0f} MB", flush=True)  # fmt: skip
    out = {"machine": machine(), "rows": rows}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
