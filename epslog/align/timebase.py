"""Build a :class:`~epslog.log.Log` from raw columns and check its time base."""

from __future__ import annotations

import numpy as np

from ..errors import ChannelError, DataError, did_you_mean
from ..io.table import Table
from ..log import REQUIRED, Log


def check_time(time: np.ndarray, *, source: str, where) -> None:
    """Raise :class:`DataError` unless ``time`` is finite and strictly increasing.

    The message names the first offending rows (``where(row)`` formats one).
    """
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        raise DataError(f"{source}: column 'time', {where(int(bad[0]))}: {time[bad[0]]!r} is not a finite time")
    step = np.diff(time)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        i = int(bad[0])
        what = "duplicate timestamp" if step[i] == 0 else "time goes backwards"
        raise DataError(
            f"{source}: column 'time': {what} at {where(i + 1)} "
            f"(t = {time[i + 1]!r} s after {time[i]!r} s at {where(i)})"
        )


def check_finite(log: Log, names, *, where) -> None:
    """Raise :class:`DataError` naming the channel and first row holding NaN or inf."""
    for name in names:
        values = log[name]
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            what = "missing value" if np.isnan(values[bad[0]]) else f"{values[bad[0]]!r}"
            raise DataError(
                f"{log.source}: channel '{name}', {where(int(bad[0]))}: {what} "
                f"({bad.size} non-finite value{'s' if bad.size > 1 else ''} in all)"
            )


def to_log(table: Table, *, required=REQUIRED) -> Log:
    """Turn a reader's :class:`Table` with canonical column names into a checked :class:`Log`.

    Raises
    ------
    ChannelError
        ``time`` or a required channel is missing (the nearest names are listed).
    DataError
        The time base is not strictly increasing, or a required channel holds
        NaN or infinite values.
    """
    if "time" not in table.columns:
        raise ChannelError(f"{table.source}: missing time column 'time'{did_you_mean('time', table.columns)}")
    cols = {name: table.float_column(name) for name in table.columns}
    time = cols.pop("time")
    check_time(time, source=table.source, where=table.where)
    log = Log(time=time, channels=cols, source=table.source)
    log.require(*required)
    check_finite(log, required, where=table.where)
    return log
