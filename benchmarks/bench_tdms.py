"""Load throughput of NI TDMS files: a DAQ's waveforms and a logging loop's channels, an hour at 1 kHz.

The recording (the lane-change scenario, 1 kHz) is written once by
:func:`epslog.testing.tdms.write_tdms_examples` as the two shipped layouts,
one segment a second as a logging loop appends them (``daq_waveforms.tdms``:
a 1 kHz and a 100 Hz group of waveforms; ``loop_segments.tdms``: one group
with a time channel), and as Parquet with the loop's samples, cached in
``benchmarks/.cache/tdms_<duration>s/``.  Each is read with
:func:`epslog.io.read_log` (to the aligned, SI, canonical log) several times
after one warm-up read; the median wall time gives rows per second.

The baseline of the same run is npTDMS reading the same file by itself
(``TdmsFile.read``, every channel's values as arrays): what epslog adds to it
(the segment scan, the bounds checks, units, alignment) is the ratio.  The
Parquet file read by :func:`epslog.io.read_log` is the second reference.
Run from the repository root::

    python -m benchmarks.bench_tdms [--duration S] [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from benchmarks.common import CACHE, ROOT, cached_files, machine, median_time


def recording(duration: float) -> dict[str, tuple[Path, Path | None]]:
    """The cached files (written on first use): the two TDMS layouts and the loop's samples as Parquet."""
    from dataclasses import replace

    from epslog.params import default_params
    from epslog.sim import SimulationSettings, recording_sensors, simulate
    from epslog.testing.tdms import write_tdms_examples
    from epslog.testing.writers import DEFAULT_ORIGIN_NS, MEASURED, TESTBED_NAMES, quantized_time, write_parquet_log
    from epslog.units import from_si

    def write(folder: Path) -> dict:
        t0 = time.perf_counter()
        loop = simulate("lane_change", default_params(), rng=np.random.default_rng(1), duration=duration)
        sensors = {channel: replace(sensor, jitter=0.0) for channel, sensor in recording_sensors().items()}
        daq = simulate("lane_change", default_params(), rng=np.random.default_rng(1), duration=duration,
                       settings=SimulationSettings(rate=1000.0, sensors=sensors))  # fmt: skip
        print(f"simulated {duration:g} s twice in {time.perf_counter() - t0:.1f} s; writing ...", flush=True)
        t0 = time.perf_counter()
        time_s = quantized_time(loop.time)
        files = write_tdms_examples(folder, {c: daq[c] for c in MEASURED}, start_ns=DEFAULT_ORIGIN_NS, rate=1000.0,
                                    loop_channels={c: loop[c] for c in MEASURED}, time=time_s,
                                    wave_segments=max(1, round(duration)),
                                    loop_segments=max(1, round(duration)))  # fmt: skip
        testbed = {TESTBED_NAMES[c][0]: from_si(loop[c], TESTBED_NAMES[c][1]) for c in MEASURED}
        units = {"t": "s", **{TESTBED_NAMES[c][0]: TESTBED_NAMES[c][1] for c in MEASURED}}
        parquet = write_parquet_log(folder / "loop.parquet", {"t": time_s, **testbed}, units=units)
        mapping = folder / "loop_parquet.toml"
        mapping.write_text('[channels]\ntime = "t"\n' + "".join(f'{c} = "{TESTBED_NAMES[c][0]}"\n' for c in MEASURED))
        files["parquet"] = (parquet, mapping)
        print(f"written in {time.perf_counter() - t0:.1f} s", flush=True)
        return files

    return cached_files(CACHE / f"tdms_{duration:g}s", write)


def nptdms_alone(path: Path) -> int:
    """npTDMS reading every channel's values of ``path``; the values read."""
    from nptdms import TdmsFile

    tdms = TdmsFile.read(path)
    return sum(len(ch[:]) for g in tdms.groups() for ch in g.channels())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="length of the recording [s]")
    parser.add_argument("--repeat", type=int, default=3, help="runs per file (the median is reported)")
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "bench_tdms.json")
    args = parser.parse_args(argv)

    from epslog.errors import EpslogWarning
    from epslog.io import read_log

    warnings.simplefilter("error", EpslogWarning)  # the recording is clean: a warning is a bug
    files = recording(args.duration)
    print(f"\nTDMS load throughput, {args.duration:g} s at 1 kHz, median of {args.repeat}; {machine()}\n")
    head = (f"{'file':22s} {'size MB':>8s} {'rows':>11s} {'median s':>9s} {'rows/s':>12s} {'npTDMS alone s':>15s} "
            f"{'ratio':>6s}")
    print(head)
    print("-" * len(head))
    rows_out = []
    for key in ("tdms_waveforms", "tdms_loop", "parquet"):
        path, mapping = files[key]
        log = read_log(path, mapping=mapping)  # warm-up: imports and first-call costs are not throughput
        wall = median_time(lambda: read_log(path, mapping=mapping), args.repeat)
        base = median_time(lambda: nptdms_alone(path), args.repeat) if key != "parquet" else None
        rate = len(log) / wall
        ratio = f"{wall / base:6.2f}" if base else "     -"
        size = path.stat().st_size / 1e6
        print(f"{path.name:22s} {size:8.1f} {len(log):11,d} {wall:9.2f} {rate:12,.0f} "
              f"{base if base else float('nan'):15.2f} {ratio}")  # fmt: skip
        rows_out.append({"file": path.name, "bytes": path.stat().st_size, "rows": len(log), "median_s": wall,
                         "rows_per_second": rate, "nptdms_alone_s": base,
                         "time_ratio_to_nptdms": wall / base if base else None})  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": machine(), "duration_s": args.duration, "repeat": args.repeat,
                                     "results": rows_out}, indent=2))  # fmt: skip
    print(f"\n{args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
