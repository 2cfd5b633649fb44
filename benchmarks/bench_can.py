"""``epslog estimate`` on CAN traces: ASC, candump and TRC against BLF, the same frames.

Five minutes (``--duration``) of the CAN example recording (the frames of
the sample DBC: EPS_1 and EPS_2 at 1 kHz, EPS_STAT at 250 Hz, RACK at
200 Hz; 2450 frames a second, 735,000 in all) are written once as BLF, ASC,
candump and TRC by python-can's writers (:func:`epslog.testing.writers.
write_examples`), cached in ``benchmarks/.cache/can_<duration>s/``.  Each
round runs ``epslog estimate FILE --map can.toml -o OUT.parquet`` once on
every trace, one after the other, so that load on the machine hits all
alike, and once more on each text trace with python-can's readers in place
of the numpy parsers (the reference, a Python object per frame); each run
is a fresh process (:func:`benchmarks.bench_e2e.run_measured`: wall time
and peak resident memory).  Reported: the medians of ``--repeat`` rounds,
each text format's time over BLF's (the target: at most 2.5 x) and its peak
memory over the interpreter's on a tiny trace, against the trace's bytes.
Run from the repository root::

    python -m benchmarks.bench_can [--duration S] [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.bench_e2e import run_measured
from benchmarks.bench_memory import measure_rounds
from benchmarks.common import CACHE, ROOT, cached_files, epslog_argv, machine

TARGET = 2.5
TEXT = ("can_asc", "can_candump", "can_trc")
#: ``epslog`` with python-can's readers in place of the numpy parsers of the text traces.
REFERENCE = """
import sys
import epslog.io.can.text as text
from epslog.io.can.frames import read_with_python_can
text.read_text = lambda path, fmt, notes, parser: read_with_python_can(path, fmt)
sys.argv[0] = "epslog"
from epslog.cli import main
main()
"""


def traces(duration: float) -> dict[str, tuple[Path, Path]]:
    """The cached traces and their map (written on first use: python-can's writers, a minute or two)."""
    from epslog.params import default_params
    from epslog.sim import simulate
    from epslog.testing.writers import MEASURED, quantized_time, write_examples

    def write(folder: Path) -> dict:
        log = simulate("lane_change", default_params(), rng=np.random.default_rng(1), duration=duration)
        return write_examples(folder, {c: log[c] for c in MEASURED}, time=quantized_time(log.time),
                              formats=("can_blf", *TEXT))  # fmt: skip

    return cached_files(CACHE / f"can_{duration:g}s", write)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=300.0, help="length of the recording [s]")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (the median is reported)")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "bench_can.json")
    args = ap.parse_args(argv)
    files = traces(args.duration)
    out = Path(tempfile.mkdtemp(prefix="bench_can_"))
    commands = {}
    for key, (path, mapping) in files.items():
        commands[key] = epslog_argv("estimate", str(path), "--map", str(mapping), "-o", str(out / f"{key}.parquet"))
        if key in TEXT:
            commands[f"{key} python-can"] = [sys.executable, "-c", REFERENCE, "estimate", str(path), "--map",
                                             str(mapping), "-o", str(out / f"{key}_ref.parquet")]  # fmt: skip
    tiny = traces(1.0)["can_blf"]
    commands["interpreter"] = epslog_argv("estimate", str(tiny[0]), "--map", str(tiny[1]), "-o", str(out / "t.parquet"))
    run_measured(commands["can_blf"])  # warm-up: the page cache, byte-compiled modules
    got = measure_rounds(commands, args.repeat)
    from epslog.io import open_source

    frames = open_source(*files["can_blf"][:1], mapping=files["can_blf"][1]).details()["frames"]
    blf_s, base_mem = got["can_blf"][0], got["interpreter"][1]
    print(f"\nepslog estimate on {frames:,d} CAN frames ({args.duration:g} s), median of {args.repeat} rounds; "
          f"{machine()}\n")  # fmt: skip
    head = f"{'trace':22s} {'MB':>6s} {'wall s':>7s} {'x BLF':>6s} {'M frames/s':>10s} {'memory/file':>11s}"
    print(head + "\n" + "-" * len(head))
    rows = []
    for name, (wall, peak) in got.items():
        if name == "interpreter":
            continue
        path = files[name.split()[0]][0]
        size = path.stat().st_size
        row = {"trace": name, "bytes": size, "wall_s": wall, "ratio_to_blf": wall / blf_s,
               "frames_per_s": frames / wall, "peak_bytes": peak, "memory_over_file": (peak - base_mem) / size}
        rows.append(row)
        print(f"{name:22s} {size / 1e6:6.1f} {wall:7.2f} {wall / blf_s:6.2f} {frames / wall / 1e6:10.2f} "
              f"{row['memory_over_file']:11.2f}")  # fmt: skip
    met = all(r["ratio_to_blf"] <= TARGET for r in rows if r["trace"] in ("can_asc", "can_candump"))
    print(f"\nASC and candump within {TARGET} x BLF: {'ok' if met else 'MISSED'}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": machine(), "duration_s": args.duration, "frames": frames,
                                     "repeat": args.repeat, "target_ratio": TARGET, "target_met": met,
                                     "rows": rows}, indent=2))  # fmt: skip
    print(f"\n{args.json}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
