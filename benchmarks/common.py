"""Shared pieces of the benchmarks: timing, the cached one-hour log, the result table."""

from __future__ import annotations

import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "benchmarks" / ".cache"
HOUR = 3600.0


def cached_files(folder: Path, write: Callable[[Path], dict]) -> dict[str, tuple[Path, Path | None]]:
    """The files a benchmark writes once into ``folder`` (``name -> (file, its map or None)``): read from the
    folder's ``files.json``, or written by ``write(folder)`` where it is missing or names a file that is gone."""
    stamp = folder / "files.json"
    if stamp.exists():
        files = {k: (Path(p), Path(m) if m else None) for k, (p, m) in json.loads(stamp.read_text()).items()}
        if all(p.exists() for p, _ in files.values()):
            return files
    folder.mkdir(parents=True, exist_ok=True)
    files = write(folder)
    stamp.write_text(json.dumps({k: [str(p), str(m) if m else None] for k, (p, m) in files.items()}))
    return files


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``repeat`` calls of ``fn`` [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def median_run(argv: list[str], repeat: int, **kwargs) -> float:
    """Median wall time of running a command ``repeat`` times [s]; it must succeed."""
    def once():
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kwargs)

    return median_time(once, repeat)


def hour_log(*, seed: int = 1) -> Path:
    """A one-hour 1 kHz simulated log (the paper scenario repeated), cached as Parquet."""
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"hour_paper_seed{seed}.parquet"
    if not path.exists():
        from epslog.sim.files import simulate_file

        simulate_file(path, scenario="paper", seed=seed, duration=HOUR)
    return path


@functools.cache
def compile_epslog() -> None:
    """Byte-compile epslog's modules, as installing it does.

    An editable install compiles a module when it is first imported, unless
    ``PYTHONDONTWRITEBYTECODE`` is set (as in some sandboxes and CI images):
    then every process would compile each module edited since the last
    compilation again, about 35 ms that a user's install never pays.
    """
    import compileall

    import epslog

    compileall.compile_dir(Path(epslog.__file__).parent, quiet=1)


def epslog_argv(*args: str) -> list[str]:
    """The command line of ``epslog ARGS`` in this interpreter (its modules byte-compiled first)."""
    compile_epslog()
    return [sys.executable, "-m", "epslog", *args]


def machine() -> str:
    """One line naming the machine the figures come from."""
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"
