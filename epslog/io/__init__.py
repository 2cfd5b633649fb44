"""Reading logs: one module per format, one :class:`~epslog.log.Log` out.

:func:`read_log` picks the reader by the file's magic bytes, then by its
suffix, reads the columns and hands them to :func:`epslog.align.to_log`,
which checks the time base and the values.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputFileError
from ..log import Log
from .table import Table

#: Reader modules by format name, and the suffixes that select them.
SUFFIXES = {
    ".csv": "csv",
    ".tsv": "csv",
    ".txt": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
}
_MAGIC = {b"PAR1": "parquet"}


def detect_format(path: Path) -> str:
    """The format name of ``path``: from its first bytes, else from its suffix."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a directory, not a log file") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    for magic, fmt in _MAGIC.items():
        if head.startswith(magic):
            return fmt
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(SUFFIXES))
        raise InputFileError(f"{path}: unknown log format '{path.suffix or '(no suffix)'}' (known: {known})")
    if fmt == "parquet":
        raise InputFileError(f"{path}: not a Parquet file (no PAR1 magic bytes); truncated or corrupt?")
    return fmt


def read_table(path: str | Path) -> Table:
    """Read the raw columns of a log file, whatever its format."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt == "csv":
        from .csv import read_csv

        return read_csv(path)
    from .parquet import read_parquet

    return read_parquet(path)


def read_log(path: str | Path) -> Log:
    """Read a log file into a :class:`~epslog.log.Log` with canonical channels, SI units.

    Raises
    ------
    InputFileError, ChannelError, DataError
        With a one-line message that names the file and, where it applies,
        the column and the first bad row.
    """
    from ..align import to_log

    return to_log(read_table(path))
