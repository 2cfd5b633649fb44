"""Load throughput of each input format for a one-hour 1 kHz recording.

The recording (the lane-change scenario repeated for an hour, 1 kHz with
jittered sample times) is written once in every format by
:func:`epslog.testing.writers.write_examples` and cached in
``benchmarks/.cache/load_3600s/``: CSV in both dialects, Parquet, MCAP in
JSON, protobuf and ROS 2 encodings (three topics at 1 kHz, one message a
sample each: 10.8 million messages) and MF4.  The ROS bags (a ROS 2 bag
directory with sqlite3 and one with MCAP storage, a ROS 1 bag: the MCAP
topics) are read by rosbags message by message, about 30 times slower than
the compiled MCAP reader: they are written for a shorter recording
(``--bag-duration``, 300 s, 0.9 million messages) in
``benchmarks/.cache/load_bags_300s/``; the figure is messages per second
all the same.  Each is then read with
:func:`epslog.io.read_log` (to the aligned, SI, canonical log) several
times after one warm-up read (imports); the median wall time gives rows
(samples) or messages per second.

A baseline of the same run puts each figure in context: ``pandas.read_csv``
(C engine) and ``pandas.read_parquet`` for the tables, the pure-Python
``mcap`` reader with its protobuf and ROS 2 decoders (and ``json.loads``) for
MCAP, measured on the first minute of each file, and asammdf's
``to_dataframe`` for MF4, rosbags' own reader and deserialiser (every
message, nothing kept) for the bags.  The targets are checked: CSV at
1 million rows per second or more, Parquet 5 million, MCAP 500 thousand
messages.  The CAN traces (``can_blf``, ``can_asc``: the frames of the
sample DBC, 2450 a second, decoded with it; cached in
``benchmarks/.cache/load_3600s_can/``) are measured in frames per second
against python-can's reader alone; BLF's target is 1 million frames a second.  Run from the repository root::

    python -m benchmarks.bench_load [--duration S] [--bag-duration S] [--repeat R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from benchmarks.common import CACHE, ROOT, cached_files, machine

TARGETS = {"csv": 1e6, "parquet": 5e6, "mcap": 5e5, "can_blf": 1e6}
#: The ROS bags, read message by message with rosbags: a shorter recording (``--bag-duration``).
BAG_FORMATS = ("rosbag2_db3", "rosbag2_mcap", "rosbag1")
#: The CAN traces: ``write_examples``' CAN examples (the frames of its DBC: EPS_1 and EPS_2 at 1 kHz,
#: EPS_STAT at 250 Hz, RACK at 200 Hz), written once into their own cache folder (the writers are slow).
CAN_FORMATS = {"can_blf": "can_blf", "can_asc": "can_asc"}
FORMATS = ("canonical_csv", "semicolon_csv", "comma_csv", "parquet", "mcap_json", "mcap_protobuf", "mcap_ros2", "mf4",
           *CAN_FORMATS, *BAG_FORMATS)  # fmt: skip


def recording(duration: float, *, bags: bool = False) -> dict[str, tuple[Path, Path | None]]:
    """The cached files (written on first use): every format but the bags and the CAN traces, or the bags only."""
    from epslog.params import default_params
    from epslog.sim import simulate
    from epslog.testing.writers import MEASURED, quantized_time, write_examples

    def write(folder: Path) -> dict:
        t0 = time.perf_counter()
        log = simulate("lane_change", default_params(), rng=np.random.default_rng(1), duration=duration)
        print(f"simulated {duration:g} s in {time.perf_counter() - t0:.1f} s; writing every format (once) ...",
              flush=True)  # fmt: skip
        t0 = time.perf_counter()
        formats = BAG_FORMATS if bags else [f for f in FORMATS if f not in BAG_FORMATS and f not in CAN_FORMATS]
        files = write_examples(folder, {c: log[c] for c in MEASURED}, time=quantized_time(log.time), formats=formats)
        print(f"written in {time.perf_counter() - t0:.1f} s", flush=True)
        return files

    return cached_files(CACHE / (f"load_bags_{duration:g}s" if bags else f"load_{duration:g}s"), write)


def can_recording(duration: float) -> dict[str, tuple[Path, Path | None]]:
    """The cached CAN traces of the recording (written on first use: python-can's writers, minutes for an hour)."""
    from epslog.params import default_params
    from epslog.sim import simulate
    from epslog.testing.writers import MEASURED, quantized_time, write_examples

    def write(folder: Path) -> dict:
        log = simulate("lane_change", default_params(), rng=np.random.default_rng(1), duration=duration)
        t0 = time.perf_counter()
        files = write_examples(folder, {c: log[c] for c in MEASURED}, time=quantized_time(log.time),
                               formats=tuple(CAN_FORMATS.values()))  # fmt: skip
        print(f"CAN traces written in {time.perf_counter() - t0:.1f} s", flush=True)
        return files

    return cached_files(CACHE / f"load_{duration:g}s_can", write)


def can_baseline(path: Path, kind: str, seconds: float = 60.0) -> tuple[int, float]:
    """Frames read and wall time of python-can's reader (a Python object per frame) over the first ``seconds``."""
    import can

    reader = (can.BLFReader if kind == "can_blf" else can.ASCReader)(str(path))
    n, t0, first = 0, time.perf_counter(), None
    for msg in reader:
        first = msg.timestamp if first is None else first
        if msg.timestamp - first > seconds:
            break
        n += 1
    return n, time.perf_counter() - t0


def median(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def mcap_baseline(path: Path, seconds: float = 60.0) -> tuple[int, float]:
    """Messages decoded and wall time of the pure-Python reader over the first ``seconds`` of ``path``."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as Protobuf
    from mcap_ros2.decoder import DecoderFactory as Ros2

    factories = [Protobuf(), Ros2()]
    decoders: dict[int, object] = {}
    n = 0
    t0 = time.perf_counter()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        end = reader.get_summary().statistics.message_start_time + int(seconds * 1e9)
        for schema, channel, message in reader.iter_messages(ending_before=end, log_time_order=True):
            if channel.message_encoding == "json":
                json.loads(message.data)
            else:
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = next(d for f in factories if (d := f.decoder_for(channel.message_encoding, schema)))
                    decoders[channel.id] = dec
                dec(message.data)
            n += 1
    return n, time.perf_counter() - t0


def bag_baseline(path: Path) -> tuple[int, float]:
    """Messages of the bag, and the wall time of rosbags alone: its reader and deserialiser, every message."""
    from epslog.io.rosbag.bags import Bag

    kind = "rosbag1" if path.suffix == ".bag" else "rosbag2"
    bag = Bag(path, kind)
    try:
        types = {name: t.msgtype for name, t in bag.topics.items()}
        t0 = time.perf_counter()
        n = sum(1 for topic, _, raw in bag.messages(list(types)) if bag.deserialize(raw, types[topic]) is not None)
        assert n == bag.message_count
        return n, time.perf_counter() - t0
    finally:
        bag.close()


def _files(path: Path) -> list[Path]:
    return [f for f in path.iterdir() if f.is_file()] if path.is_dir() else [path]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="length of the recording [s]")
    parser.add_argument("--bag-duration", type=float, default=300.0,
                        help="length of the ROS bag recording [s] (rosbags decodes about 100 thousand messages/s)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per format (the median is reported)")
    parser.add_argument("--formats", default=",".join(FORMATS), help="comma-separated subset of " + ", ".join(FORMATS))
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "bench_load.json")
    args = parser.parse_args(argv)

    import pandas as pd

    from epslog.errors import EpslogWarning
    from epslog.io import read_log

    warnings.simplefilter("error", EpslogWarning)  # the recording is clean: a warning is a bug
    wanted = args.formats.split(",")
    own = [f for f in wanted if f not in BAG_FORMATS and f not in CAN_FORMATS]
    files = recording(args.duration) if own else {}
    if any(f in BAG_FORMATS for f in wanted):
        files.update(recording(args.bag_duration, bags=True))
    if any(f in CAN_FORMATS for f in wanted):
        files.update(can_recording(args.duration))
    rows_out = []
    bags = f" (ROS bags {args.bag_duration:g} s)" if any(f in BAG_FORMATS for f in wanted) else ""
    print(f"\nload throughput, {args.duration:g} s at 1 kHz{bags}, median of {args.repeat}; {machine()}\n")
    head = f"{'format':14s} {'size MB':>8s} {'items':>11s} {'median s':>9s} {'per second':>12s} {'baseline':>26s} {'ratio':>6s}  target"
    print(head)
    print("-" * len(head))
    for fmt in wanted:
        path, mapping = files[fmt]
        read_log(path, mapping=mapping)  # warm-up: imports and first-call costs are not throughput
        wall, log = median(lambda: read_log(path, mapping=mapping), args.repeat)
        kind = "mcap" if fmt.startswith("mcap") else ("csv" if fmt.endswith("csv") else fmt)
        if fmt in BAG_FORMATS:
            kind, unit = "rosbag", "msg"
            items, t_base = bag_baseline(path)
            base_rate, base_name = items / t_base, f"rosbags alone, {args.bag_duration:g} s"
        elif kind in CAN_FORMATS:
            from epslog.io import open_source

            items, unit = open_source(path, mapping=mapping).details()["frames"], "frames"
            n_base, t_base = can_baseline(path, kind)
            base_rate, base_name = n_base / t_base, "python-can reader, 1st min"
        elif kind == "mcap":
            from epslog.io.mcap import McapSource

            items = sum(t.count for t in McapSource(path).topics.values())
            unit = "msg"
            n_base, t_base = mcap_baseline(path)
            base_rate, base_name = n_base / t_base, "mcap pure Python, 1st min"
        else:
            items, unit = len(log), "rows"
            if fmt == "canonical_csv":
                t_base, _ = median(lambda: pd.read_csv(path, engine="c"), 1)
                base_name = "pandas.read_csv"
            elif fmt == "semicolon_csv":
                t_base, _ = median(lambda: pd.read_csv(path, sep=";", decimal=",", skiprows=[1], engine="c"), 1)
                base_name = "pandas.read_csv"
            elif fmt == "comma_csv":
                t_base, _ = median(lambda: pd.read_csv(path, engine="c", parse_dates=["Timestamp"]), 1)
                base_name = "pandas.read_csv dates"
            elif fmt == "parquet":
                t_base, _ = median(lambda: pd.read_parquet(path), args.repeat)
                base_name = "pandas.read_parquet"
            else:
                from asammdf import MDF

                def mdf_frame():
                    with MDF(path) as mdf:
                        return mdf.to_dataframe()

                t_base, _ = median(mdf_frame, 1)
                base_name = "asammdf to_dataframe"
            base_rate = items / t_base
        rate = items / wall
        target = TARGETS.get(kind)
        verdict = "" if target is None else f"{'ok' if rate >= target else 'MISSED'} (>= {target:,.0f} {unit}/s)"
        size = sum(f.stat().st_size for f in _files(path)) / 1e6
        print(f"{fmt:14s} {size:8.1f} {items:11,d} {wall:9.2f} {rate:12,.0f} {base_name:>21s} {base_rate:>9,.0f}/s "
              f"{rate / base_rate:5.1f}x  {verdict}")  # fmt: skip
        rows_out.append({
            "format": fmt, "file": str(path), "bytes": int(size * 1e6), "items": items, "unit": unit,
            "median_s": wall, "per_second": rate, "baseline": base_name, "baseline_per_second": base_rate,
            "ratio": rate / base_rate, "target_per_second": target, "target_met": None if target is None else rate >= target,
        })  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": machine(), "duration_s": args.duration, "repeat": args.repeat,
                                     "results": rows_out}, indent=2))  # fmt: skip
    print(f"\n{args.json}")
    return 0 if all(r["target_met"] is not False for r in rows_out) else 1


if __name__ == "__main__":
    raise SystemExit(main())
