"""The logs of a batch: files, folders and globs expanded (:func:`collect_logs`), epslog's own outputs left out."""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from ..errors import InputFileError
from .outcome import LogOutcome, error_outcome


def _log_suffixes() -> tuple[str, ...]:
    from ..io import suffixes

    return tuple(sorted(suffixes()))


def collect_logs(paths: Iterable[str | Path], *, skipped: list[str] | None = None) -> tuple[list[str], list[LogOutcome]]:
    """Expand files, folders (searched recursively for log suffixes) and globs.

    A folder that is itself one log (a ROS 2 bag directory) is that log, and
    a search does not look inside it for its storage files.  A folder or a
    glob leaves out the files epslog itself wrote (:func:`written_by_epslog`:
    estimates), which are no logs; their paths go to ``skipped`` if given.
    A file named on its own is taken as it is.

    Returns
    -------
    (list of str, list of LogOutcome)
        The log paths, in the order given (each once), and an error outcome
        for each argument that names no log.
    """
    suffixes = _log_suffixes()
    found: list[str] = []
    errors: list[LogOutcome] = []
    seen: set[str] = set()

    def add(p: Path, *, searched: bool = True) -> None:
        key = os.path.realpath(p)
        if key in seen:
            return
        seen.add(key)
        if searched and p.is_file() and written_by_epslog(p) is not None:
            if skipped is not None:
                skipped.append(str(p))
        else:
            found.append(str(p))

    for raw in paths:
        arg = str(raw)
        p = Path(arg)
        if p.is_dir() and _log_directory(p):
            add(p)
        elif p.is_dir():
            files = _logs_in(p, suffixes)
            if not files:
                errors.append(error_outcome(arg, InputFileError(
                    f"{arg}: no log files in this folder (looked for {', '.join(suffixes)})")))  # fmt: skip
            before = len(found)
            for f in files:
                add(f)
            if files and len(found) == before and all(written_by_epslog(f) for f in files):
                errors.append(error_outcome(arg, InputFileError(
                    f"{arg}: no log files in this folder, only {len(files)} written by epslog (estimates)")))  # fmt: skip
        elif p.exists():
            add(p, searched=False)
        elif glob.has_magic(arg):
            files = sorted(Path(f) for f in glob.glob(arg, recursive=True)
                           if Path(f).is_file() or _log_directory(Path(f)))  # fmt: skip
            if not files:
                errors.append(error_outcome(arg, InputFileError(f"{arg}: no file matches this pattern")))
            for f in files:
                add(f)
        else:
            errors.append(error_outcome(arg, InputFileError(f"{arg}: no such file or folder")))
    return found, errors


def written_by_epslog(path: str | Path) -> str | None:
    """What output of epslog's ``path`` is (``'estimate'``), or ``None`` for a file epslog did not write.

    Told by what epslog writes into the file, not by its name: an estimate
    Parquet file's schema metadata (``epslog.method``), an estimate CSV
    file's header (exactly :attr:`epslog.observers.run.Estimates.COLUMNS`).
    A simulated log (``epslog simulate``) is a log, and ``None``.  A file
    that cannot be read is ``None`` too: the reader reports it.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            import pyarrow as pa
            import pyarrow.parquet as pq

            try:
                meta = pq.read_schema(path).metadata or {}
            except (pa.ArrowException, ValueError):
                return None
            return "estimate" if b"epslog.method" in meta else None
        if suffix in (".csv", ".tsv", ".txt"):
            from ..observers.estimates import Estimates

            with open(path, "rb") as f:
                head = f.readline(4096).decode("utf-8", "replace").strip().lstrip("\ufeff")
            return "estimate" if tuple(n.strip() for n in head.split(",")) == Estimates.COLUMNS else None
    except OSError:
        return None
    return None


def _log_directory(path: Path) -> bool:
    from ..io.registry import directory_format

    return directory_format(path) is not None


def _logs_in(folder: Path, suffixes: Sequence[str]) -> list[Path]:
    """The log files and log directories below ``folder``, sorted; hidden ones left out."""
    found = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for d in list(dirs):
            if _log_directory(here / d):
                found.append(here / d)
                dirs.remove(d)  # its storage files belong to it
        found += [here / f for f in files if not f.startswith(".") and Path(f).suffix.lower() in suffixes]
    return sorted(found)
