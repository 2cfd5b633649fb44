"""What a source says of itself for ``epslog info``: its groups of signals, their fields and clocks.

Every reader's :meth:`~epslog.io.source.Source.groups` returns these;
:mod:`epslog.io.info` puts them in its report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..numerics.stats import median

if TYPE_CHECKING:
    from ..align.series import Clock


@dataclass(kw_only=True)
class ClockInfo:
    """Sample times of a group.

    Attributes
    ----------
    label : str
        The clock (``"column 'time'"``, ``"topic '/eps/motor' (log time)"``).
    samples : int
        Number of samples.
    start, end : float
        First and last sample time [s].
    rate_hz : float or None
        Median sample rate [Hz].
    gaps : list of [float, float]
        Steps longer than the gap factor times the median period: [start, end] [s].
    problem : str or None
        Timestamps that are not finite or not strictly increasing.
    """

    label: str
    samples: int
    start: float
    end: float
    rate_hz: float | None
    gaps: list[list[float]] = field(default_factory=list)
    problem: str | None = None


@dataclass(kw_only=True)
class FieldInfo:
    """One signal: its name (as a mapping names it), unit and type.

    Attributes
    ----------
    empty : int or None
        Its empty, NaN or infinite values (counted for table columns; ``None``
        where they are not counted).
    note : str
        What reading makes of them (a column read at its own rate).
    """

    name: str
    unit: str | None
    type: str
    numeric: bool
    empty: int | None = None
    note: str = ""


@dataclass(kw_only=True)
class GroupInfo:
    """Signals sampled together: a table, an MCAP topic, an MDF data group."""

    name: str
    kind: str
    description: str
    clock: ClockInfo | None
    fields: list[FieldInfo]


def clock_info(clock: Clock, *, gap_factor: float) -> ClockInfo:
    """Samples, span, median rate and gaps of a :class:`~epslog.align.Clock`."""
    t = np.asarray(clock.time, dtype=np.float64)
    problem = None
    finite = np.isfinite(t)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        problem = f"non-finite time at {clock.where(i)}"
        t = t[finite]
    steps = np.diff(t)
    if problem is None and np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        problem = f"{'duplicate timestamp' if steps[i] == 0 else 'time goes backwards'} at {clock.where(i + 1)}"
    good = steps[steps > 0]
    period = median(good) if good.size else None
    gaps = []
    if period:
        big = np.flatnonzero(steps > gap_factor * period)
        gaps = [[float(t[i]), float(t[i + 1])] for i in big]
    return ClockInfo(
        label=clock.label,
        samples=int(t.size),
        start=float(t[0]) if t.size else float("nan"),
        end=float(t[-1]) if t.size else float("nan"),
        rate_hz=1.0 / period if period else None,
        gaps=gaps,
        problem=problem,
    )


def strip_path(message: str, path: str | Path) -> str:
    """``message`` without its leading ``"<path>: "``, for a report that names the file once."""
    prefix = f"{path}: "
    return message[len(prefix) :] if message.startswith(prefix) else message
