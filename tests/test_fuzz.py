"""Corrupt files: one ``Error:`` line (exit 3) or a read up to the damage, never an abort, a hang or a traceback.

Each sample file of ``sample_logs/formats`` (written by the real writers of
each format) is mutated with a seeded generator: bytes flipped, a region
zeroed, the file cut short, or a length-like field (a little-endian integer
that could be a size or an offset into the file) overwritten with a hostile
value.  Each mutant is read by one ``python -m epslog`` subprocess, ``info``,
``estimate -o`` or ``validate --json`` with the sample's map, under a time
limit (killed with SIGKILL after it) and a 4 GB address-space limit; it must
exit 0 or 3, print no traceback, leave no output file behind when it fails,
and not die of a signal (an abort is -6 or 134).

``EPSLOG_FUZZ=N`` runs N mutants of each format instead of the few of the
normal run; ``EPSLOG_FUZZ_SEED`` changes the base seed.  A failure names the
seed, the mutation (offsets and values) and the command, which is enough to
write the same file again with :func:`mutate`.  ``python tests/test_fuzz.py``
prints the outcomes per format (exit 0, 3, traceback, abort, hang, other).
"""

from __future__ import annotations

import importlib.util
import os
import resource
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "sample_logs" / "formats"
#: Where the ``epslog`` under test is imported from (put first on the commands' path).
CODE = Path(importlib.util.find_spec("epslog").origin).resolve().parent.parent
#: Mutants of each format in the normal test run, and with EPSLOG_FUZZ=N.
COUNT = int(os.environ.get("EPSLOG_FUZZ", "6"))
BASE_SEED = int(os.environ.get("EPSLOG_FUZZ_SEED", "25"))
TIME_LIMIT = 60.0  # [s] of wall time a command may take before it is killed
MEMORY_LIMIT = 4 << 30  # [bytes] of address space

#: Sample file (or bag folder) -> its map; for a folder, the file in it that is mutated.
FORMATS = {
    "json.mcap": ("mcap.toml", None),
    "protobuf.mcap": ("mcap.toml", None),
    "ros2.mcap": ("mcap.toml", None),
    "ros1.bag": ("mcap.toml", None),
    "ros2_mcap": ("mcap.toml", "ros2_mcap.mcap"),
    "ros2_sqlite3": ("mcap.toml", "ros2_sqlite3.db3"),
    "can.blf": ("can.toml", None),
    "can.asc": ("can.toml", None),
    "can.log": ("can.toml", None),
    "can.trc": ("can.toml", None),
    "can_bus.mf4": ("can.toml", None),
    "testbed.mf4": ("testbed_mf4.toml", None),
    "testbed.parquet": ("testbed_parquet.toml", None),
    "canonical.csv": (None, None),
    "daq_export.csv": ("daq_export.toml", None),
    "dspace_export.csv": ("dspace_export.toml", None),
    "can_export.csv": ("can_export.toml", None),
    "daq_waveforms.tdms": ("daq_waveforms.toml", None),
    "loop_segments.tdms": ("loop_segments.toml", None),
    "mat_v4.mat": ("mat_flat.toml", None),
    "mat_simulink.mat": ("mat_simulink.toml", None),
    "mat_v73_struct.mat": ("mat_struct.toml", None),
}
#: Values written over a length-like field: all ones, the sign bit, past any file, zero.
HOSTILE = (0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFFFFFFFFFF, 0x7FFFFFFFFFFFFFFF, 1 << 40, 0)


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """A mutant of ``data`` and what was done to it (offsets, values): a flip, a zeroed region, a cut or a length."""
    b = bytearray(data)
    n = len(b)
    kind = rng.choice(["flip", "zero", "cut", "length"], p=[0.4, 0.2, 0.15, 0.25])
    if kind == "flip":
        at = sorted(int(x) for x in rng.integers(0, n, size=int(rng.integers(1, 4))))
        for a in at:
            b[a] = int(rng.integers(0, 256))
        return bytes(b), "flip " + ", ".join(f"b[{a}]=0x{b[a]:02x}" for a in at)
    if kind == "zero":
        width = int(rng.integers(8, 4097))
        at = int(rng.integers(0, max(n - width, 1)))
        b[at : at + width] = bytes(len(b[at : at + width]))
        return bytes(b), f"zero b[{at}:{at + width}]"
    if kind == "cut":
        at = int(rng.integers(1, n))
        return bytes(b[:at]), f"cut at {at} of {n}"
    # a little-endian u32 or u64 that could be a length or an offset into the file (1 .. file size)
    width = int(rng.choice([4, 8]))
    words = np.frombuffer(bytes(b[: n - n % width]), dtype=f"<u{width}")
    cand = np.flatnonzero((words >= 1) & (words <= n)) * width
    at = int(rng.choice(cand)) if cand.size else int(rng.integers(0, n - width))
    value = int(rng.choice(HOSTILE)) & ((1 << (8 * width)) - 1)
    b[at : at + width] = value.to_bytes(width, "little")
    return bytes(b), f"u{8 * width} at b[{at}] = 0x{value:x}"


@dataclass
class Outcome:
    """What one command did with one mutant."""

    name: str
    seed: int
    mutation: str
    command: list[str]
    code: int | None  # None: killed after the time limit
    stderr: str
    left: list[str]  # output files left behind after a failure

    @property
    def verdict(self) -> str:
        if self.code is None:
            return "hang"
        if self.code in (-6, 134) or "panicked" in self.stderr or "memory allocation of" in self.stderr:
            return "abort"
        if "Traceback" in self.stderr or "Exception ignored" in self.stderr:
            return "traceback"
        if self.code < 0:
            return f"signal {-self.code}"
        if self.left:
            return "output left"
        return {0: "exit 0", 3: "exit 3"}.get(self.code, f"exit {self.code}")

    def __str__(self) -> str:
        tail = "\n".join(self.stderr.strip().splitlines()[-6:])
        return (f"{self.name}: seed {self.seed}, {self.mutation}: {' '.join(self.command)} -> {self.verdict}"
                f"{' ' + str(self.left) if self.left else ''}\n{tail}")  # fmt: skip


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_mutant(name: str, k: int, seed: int, workdir: Path) -> Outcome:
    """Write mutant ``k`` of sample ``name`` (from ``seed``) under ``workdir`` and run one command over it."""
    mapping, inner = FORMATS[name]
    rng = np.random.default_rng(seed)
    src = SAMPLES / name
    if inner is not None:
        target = workdir / name
        shutil.copytree(src, target)
        victim = target / inner
    else:
        target = victim = workdir / name
    mutant, what = mutate((src / inner if inner else src).read_bytes(), rng)
    victim.write_bytes(mutant)
    verb = ("info", "estimate", "validate")[k % 3]
    cmd = [sys.executable, "-m", "epslog", verb, str(target)]
    if mapping:
        cmd += ["--map", str(SAMPLES / mapping)]
    out = workdir / ("estimates.csv" if verb == "estimate" else "metrics.json")
    if verb == "estimate":
        cmd += ["-o", str(out)]
    elif verb == "validate":
        cmd += ["--json", str(out)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(CODE), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("RUST_BACKTRACE", None)
    try:
        proc = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, errors="replace",
                              timeout=TIME_LIMIT, preexec_fn=_limits, stdin=subprocess.DEVNULL)  # fmt: skip
        code, stderr = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired as exc:  # subprocess.run kills the child with SIGKILL
        code, stderr = None, exc.stderr.decode("utf-8", "replace") if isinstance(exc.stderr, bytes) else ""
    left = [out.name] if code not in (0, None) and out.exists() else []
    return Outcome(name, seed, what, [Path(c).name if c.startswith(str(workdir)) else c for c in cmd[1:]],
                   code, stderr, left)  # fmt: skip


def run_format(name: str, count: int, base_seed: int = BASE_SEED) -> list[Outcome]:
    """``count`` mutants of ``name``, two commands at a time (one subprocess per mutant)."""
    index = list(FORMATS).index(name)

    def one(k: int) -> Outcome:
        with tempfile.TemporaryDirectory(prefix="epslog-fuzz-") as tmp:
            return run_mutant(name, k, base_seed * 100_003 + index * 1009 + k, Path(tmp))

    with ThreadPoolExecutor(max(2, min(4, os.cpu_count() or 2))) as pool:
        return list(pool.map(one, range(count)))


@pytest.mark.parametrize("name", list(FORMATS))
def test_corrupt_files_end_in_an_error_or_a_read(name):
    bad = [o for o in run_format(name, COUNT) if o.verdict not in ("exit 0", "exit 3")]
    assert not bad, "\n\n".join(str(o) for o in bad)


def test_mutations_are_reproducible_from_the_seed():
    data = (SAMPLES / "json.mcap").read_bytes()
    a = [mutate(data, np.random.default_rng(s)) for s in range(20)]
    b = [mutate(data, np.random.default_rng(s)) for s in range(20)]
    assert a == b
    assert all(m != data for m, _ in a)
    assert {w.split()[0] for _, w in a} >= {"flip", "zero", "cut"}


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Outcomes of seeded mutants of each sample format.")
    parser.add_argument("--count", type=int, default=COUNT, help="mutants per format")
    parser.add_argument("--seed", type=int, default=BASE_SEED)
    parser.add_argument("--formats", default=",".join(FORMATS))
    args = parser.parse_args()
    for fmt in args.formats.split(","):
        outcomes = run_format(fmt, args.count, args.seed)
        tally = Counter(o.verdict for o in outcomes)
        print(f"{fmt:18s} " + ", ".join(f"{v}: {n}" for v, n in sorted(tally.items())), flush=True)
        for o in outcomes:
            if o.verdict not in ("exit 0", "exit 3"):
                print("    " + str(o).replace("\n", "\n    "), flush=True)
