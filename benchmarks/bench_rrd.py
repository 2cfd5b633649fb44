"""Rerun output on a one-hour 1 kHz log: time of ``estimate --rrd`` against ``estimate``, and size.

The size is compared with the raw float64 data the recording holds: every
logged value, and the time column of each entity, at 8 bytes.  Run from the
repository root::

    python -m benchmarks.bench_rrd [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from benchmarks.common import epslog_argv, hour_log, machine, median_run


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    log = hour_log()
    with tempfile.TemporaryDirectory() as tmp:
        out, rrd = Path(tmp) / "est.parquet", Path(tmp) / "est.rrd"
        base = median_run(epslog_argv("estimate", str(log), "-o", str(out)), args.repeat)
        with_rrd = median_run(epslog_argv("estimate", str(log), "-o", str(out), "--rrd", str(rrd)), args.repeat)
        from epslog.outputs.rrd import read_rrd_series

        series = read_rrd_series(rrd)
        raw = sum(t.size * 8 + v.size * 8 for t, v in series.values())
        size = rrd.stat().st_size
    result = {
        "benchmark": "rrd", "machine": machine(), "log": str(log), "repeat": args.repeat,
        "estimate_s": base, "estimate_rrd_s": with_rrd, "time_ratio": with_rrd / base,
        "rrd_bytes": size, "raw_float64_bytes": raw, "size_ratio": size / raw,
    }  # fmt: skip
    print(f"rrd on a one-hour 1 kHz log, median of {args.repeat} ({machine()})")
    print(f"  estimate          {base:7.2f} s")
    print(f"  estimate --rrd    {with_rrd:7.2f} s   ratio {with_rrd / base:.2f} (target <= 3)")
    print(f"  .rrd size  {size / 1e6:9.1f} MB   raw float64 {raw / 1e6:.1f} MB   ratio {size / raw:.3f} (target <= 1.1)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
