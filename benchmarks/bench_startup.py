"""Start-up: ``epslog --help`` and ``epslog info`` on a small file against a bare ``python -c pass``.

Each command is a fresh interpreter; medians of ``--repeat`` runs, the first
run of each discarded (disk cache).  Run from the repository root::

    python -m benchmarks.bench_startup [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.common import ROOT, epslog_argv, machine, median_run


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    small = ROOT / "sample_logs" / "formats" / "canonical.csv"
    commands = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "epslog --help": epslog_argv("--help"),
        f"epslog info {small.relative_to(ROOT)}": epslog_argv("info", str(small)),
    }
    times = {}
    for name, argv_ in commands.items():
        median_run(argv_, 1)
        times[name] = median_run(argv_, args.repeat)
    bare = times["python -c pass"]
    result = {"benchmark": "startup", "machine": machine(), "repeat": args.repeat,
              "seconds": times, "over_bare_s": {k: v - bare for k, v in times.items()}}  # fmt: skip
    print(f"start-up, median of {args.repeat} ({machine()})")
    for name, t in times.items():
        print(f"  {name:45} {t:6.3f} s   {t - bare:+.3f} s over bare python (target <= +0.3)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
