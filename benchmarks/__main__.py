"""All benchmarks, one table: ``python -m benchmarks`` from the repository root.

Runs each benchmark module in a fresh interpreter (they generate and cache
their own long logs under ``benchmarks/.cache/``; the first run of the load
benchmark writes about 2 GB and takes minutes), collects their JSON into
``benchmarks/results/``, prints one table of the figures with their targets,
and writes it as ``benchmarks/results/summary.json`` so that runs can be
compared.  ``--only observers,e2e`` runs a subset.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from benchmarks.common import ROOT, machine

RESULTS = ROOT / "benchmarks" / "results"
BENCHMARKS = ("observers", "kalman", "load", "can", "e2e", "rrd", "batch", "memory", "startup")
#: Extra runs of a benchmark with other arguments: the batch on one-minute
#: logs (where the fixed start-up weighs most), on five-minute logs (a
#: typical testbed manoeuvre recording) and on ten-minute ones.
VARIANTS = {"batch": (("batch_60s", ["--duration", "60"]), ("batch_300s", ["--duration", "300"]),
                      ("batch_600s", ["--duration", "600"]))}  # fmt: skip


def _run(name: str, label: str | None = None, extra: list[str] = ()) -> dict:
    out = RESULTS / f"bench_{label or name}.json"
    argv = [sys.executable, "-m", f"benchmarks.bench_{name}", "--json", str(out), *extra]
    out.unlink(missing_ok=True)
    # a benchmark may exit 1 when it misses a target; its figures are still what we report
    subprocess.run(argv, check=False, cwd=ROOT)
    if not out.exists():
        raise SystemExit(f"benchmarks.bench_{name} wrote no results")
    return json.loads(out.read_text())


def _rows(name: str, r: dict) -> list[tuple[str, str, str]]:
    """(measurement, figure, target) rows of one benchmark's JSON."""
    if name == "observers":
        return [(f"observers {x['method']} ({x.get('kernel', 'numba JIT')}), one pass of A+B+C",
                 f"{x['compiled_samples_per_s'] / 1e6:.1f} M samples/s = {x['ratio']:.0f} x plain Python",
                 ">= 20 M samples/s") for x in r["rows"]]  # fmt: skip
    if name == "kalman":
        return [(f"{x['method']}, one pass over 1 h", f"{x['samples_per_s'] / 1e6:.1f} M samples/s = "
                 f"{x['ratio_to_implicit']:.2f} x implicit", "") for x in r["rows"]]  # fmt: skip
    if name == "load":
        target = {"csv": ">= 1 M rows/s", "parquet": ">= 5 M rows/s", "mcap": ">= 500 k msg/s"}
        rows = []
        for x in r["results"]:
            kind = "mcap" if x["format"].startswith("mcap") else ("csv" if x["format"].endswith("csv") else x["format"])
            rows.append((f"load {x['format']}", f"{x['per_second'] / 1e6:.2f} M {x.get('unit', 'items')}/s",
                         target.get(kind, "")))  # fmt: skip
        return rows
    if name == "can":
        return [(f"estimate, {x['trace'].replace('can_', '')} over BLF, {r['frames']:,d} frames ({r['duration_s']:g} s)",
                 f"{x['ratio_to_blf']:.2f} x ({x['wall_s']:.2f} s), peak {x['memory_over_file']:.1f} x the file",
                 "<= 2.5 x" if x["trace"] in ("can_asc", "can_candump") else "")
                for x in r["rows"] if x["trace"] != "can_blf"]  # fmt: skip
    if name == "e2e":
        return [
            ("estimate, 1 h Parquet -> Parquet", f"{r['estimate_s']:.2f} s = {r['time_ratio']:.2f} x read+write",
             "<= 1.5 x"),
            ("peak memory over the interpreter", f"{r['memory_ratio']:.2f} x the decoded input", "<= 2 x"),
        ]  # fmt: skip
    if name == "rrd":
        return [
            ("estimate --rrd, 1 h", f"{r['time_ratio']:.2f} x estimate alone ({r['estimate_rrd_s']:.2f} s)", "<= 3 x"),
            (".rrd size", f"{r['rrd_bytes'] / 1e6:.0f} MB = {r['size_ratio']:.3f} x raw float64", "<= 1.1 x"),
        ]
    if name == "batch":
        return [(f"batch --jobs 2 over --jobs 1, {r.get('logs', 20)} logs of {r.get('duration_s', 60):g} s",
                 f"{r['speedup_wall']:.2f} x wall, {r['speedup_marginal']:.2f} x per log", ">= 1.7 x")]  # fmt: skip
    if name == "memory":
        return _memory_rows(r)
    if name == "startup":
        return [(k, f"+{v:.3f} s over python -c pass", "<= +0.3 s") for k, v in r["over_bare_s"].items()
                if k != "python -c pass"]  # fmt: skip
    return []


def _memory_rows(r: dict) -> list[tuple[str, str, str]]:
    """A row per command: the hour's time against ``estimate``'s, and the longest log's against the hour's."""
    by = {}
    for x in r["rows"]:
        by.setdefault(x["command"], {})[x["hours"]] = x
    rows = []
    for command, runs in by.items():
        if command == "estimate":
            continue
        hour = runs[1]
        figure = (f"{hour['wall_s']:.2f} s = {hour['ratio_to_estimate']:.2f} x estimate, "
                  f"peak {hour['peak_bytes'] / 1e6:.0f} MB")  # fmt: skip
        longest = max(runs)
        if longest > 1:
            x = runs[longest]
            figure += (f" / {longest} h: {x['wall_s'] / hour['wall_s']:.1f} x the hour, peak "
                       f"{x['peak_bytes'] / 1e6:.0f} MB = {x['peak_bytes'] / hour['peak_bytes']:.2f} x")  # fmt: skip
        target = "<= 2 x estimate, peak within 10 %" if command == "validate --method implicit" else "peak within 10 %"
        rows.append((f"{command}, 1 h / 6 h Parquet (block by block)", figure, target))
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(BENCHMARKS), help="comma-separated subset of " + ", ".join(BENCHMARKS))
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    results, rows = {}, []
    for name in args.only.split(","):
        for label, extra in VARIANTS.get(name, ((name, []),)):
            results[label] = _run(name, label, extra)
            rows += _rows(name, results[label])
    print(f"\nepslog benchmarks ({machine()}); medians, ratios against baselines of the same run\n")
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"| {'measurement'.ljust(w0)} | {'figure'.ljust(w1)} | target |")
    print(f"|{'-' * (w0 + 2)}|{'-' * (w1 + 2)}|---|")
    for a, b, c in rows:
        print(f"| {a.ljust(w0)} | {b.ljust(w1)} | {c} |")
    (RESULTS / "summary.json").write_text(json.dumps({"machine": machine(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
