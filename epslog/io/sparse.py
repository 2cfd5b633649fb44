"""Table columns with empty cells: a slower channel merged into a faster table.

A DAQ that exports channels of several rates into one table leaves the cells
of a slow channel empty in the rows between its samples (a 200 Hz rack force
in a 1 kHz table: four empty cells in every five).  :func:`sparsity` counts
the empty (or NaN, or infinite) cells of a column and says whether its finite
samples can be read as a channel of its own, on their own clock, which
:func:`epslog.align.align` then aligns like an MCAP topic at a lower rate:

* **regular**: its finite samples are at least 1.5 table periods apart and
  every step between them is within a quarter of their median step (or one
  table period, where that is more) of it: every k-th row, or a slower rate
  on the nearest rows.  Read on its own clock, required channel or not.
* **irregular**, with short gaps: the empty cells follow no such pattern (a
  dropout here and there) but no step between finite samples is longer than
  the gap factor times their median step.  An *optional* channel (a
  reference) is read on its finite samples too, interpolated across the
  gaps; a *required* channel is left as it is, so that its empty cells stay
  the error they are (or are filled with ``--fill``).
* otherwise (long gaps, empty cells only before its first or after its last
  sample, fewer than three samples): left as it is, on the table's clock.

Either way the count of empty cells is reported by ``epslog info``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.stats import median

#: The finite samples of a regular column are at least this many table periods apart [-].
MIN_SLOWDOWN = 1.5
#: The steps of a regular column are within this fraction of their median step [-] (or one table period).
REGULAR_TOLERANCE = 0.25


@dataclass(frozen=True, kw_only=True)
class Sparsity:
    """The empty cells of one column and what reading it makes of them.

    Attributes
    ----------
    rows : int
        Cells of the column (rows of the table).
    empty : int
        Cells that are empty, NaN or infinite.
    samples : int
        Finite cells.
    pattern : str
        ``"regular"``, ``"irregular"``, ``"ends"`` (empty cells only before
        the first or after the last finite one) or ``"few"`` (fewer than three
        finite cells).
    rate_hz : float or None
        Median rate of the finite samples [Hz].
    every : int or None
        The row step between finite samples, when it is always the same.
    longest_step : float or None
        Longest step between finite samples [s].
    own_clock : bool
        Whether the column is read on its finite samples, on their own clock.
    """

    rows: int
    empty: int
    samples: int
    pattern: str
    rate_hz: float | None = None
    every: int | None = None
    longest_step: float | None = None
    own_clock: bool = False

    def describe(self) -> str:
        """``2400 of 3001 cells empty or not finite, on a regular pattern (every 5th row, 200 Hz): ...``."""
        out = f"{self.empty} of {self.rows} cells empty or not finite"
        if self.pattern == "regular":
            step = f"every {_ordinal(self.every)} row, " if self.every else ""
            out += f", on a regular pattern ({step}{self.rate_hz:.6g} Hz)"
        elif self.pattern == "irregular" and self.longest_step is None:
            out += ", irregular (the times of its finite samples do not increase)"
        elif self.pattern == "irregular":
            out += f", irregular (steps up to {self.longest_step:.6g} s between its finite samples)"
        if self.own_clock:
            out += f": read at its own rate, on its {self.samples} finite samples"
        return out


def _ordinal(k: int) -> str:
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def table_period(time: np.ndarray) -> float | None:
    """The median step of a table's time column [s] (of at most 2**17 evenly spread steps)."""
    t = np.asarray(time, dtype=np.float64)
    stride = max(1, t.size >> 17)
    steps = t[1::stride] - t[:-1:stride]
    steps = steps[np.isfinite(steps) & (steps > 0)]
    return median(steps) if steps.size else None


def sparsity(
    time: np.ndarray, values: np.ndarray, *, period: float | None, gap_factor: float, required: bool
) -> tuple[Sparsity, np.ndarray] | None:
    """How column ``values`` on the table times ``time`` is empty, and the rows of its finite samples.

    Parameters
    ----------
    time : ndarray, shape (n,)
        The table's sample times [s].
    values : ndarray, shape (n,)
        The column, float64.
    period : float or None
        The table's median period [s] (:func:`table_period`).
    gap_factor : float
        A step longer than this many median steps of the column is a gap [-].
    required : bool
        Whether the column is a required channel (then only a regular pattern
        gives it a clock of its own).

    Returns
    -------
    (Sparsity, ndarray of int) or None
        ``None`` when every cell is finite.
    """
    if np.isfinite(np.add.reduce(values)):
        return None  # a finite sum: every value is finite (a NaN or an infinity would make it one)
    finite = np.isfinite(values)
    if finite.all():
        return None  # the sum overflowed
    good = np.flatnonzero(finite)
    rows, samples = int(values.size), int(good.size)
    base = {"rows": rows, "empty": rows - samples, "samples": samples}
    if samples < 3:
        return Sparsity(**base, pattern="few"), good
    if int(good[-1] - good[0]) + 1 == samples:
        return Sparsity(**base, pattern="ends"), good
    t = np.asarray(time, dtype=np.float64)[good]
    steps = np.diff(t)
    if not (np.isfinite(steps).all() and (steps > 0).all()):
        # bad timestamps: left to the alignment's checks, which name the row
        return Sparsity(**base, pattern="irregular"), good
    step = median(steps)
    row_steps = np.diff(good)
    every = int(row_steps[0]) if (row_steps == row_steps[0]).all() else None
    tolerance = max(REGULAR_TOLERANCE * step, 1.01 * (period or 0.0))
    regular = period is not None and step >= MIN_SLOWDOWN * period and bool((np.abs(steps - step) <= tolerance).all())
    longest = float(steps.max())
    short = longest <= gap_factor * step
    return Sparsity(**base, pattern="regular" if regular else "irregular", rate_hz=1.0 / step, every=every,
                    longest_step=longest, own_clock=regular or (short and not required)), good  # fmt: skip


__all__ = ["MIN_SLOWDOWN", "REGULAR_TOLERANCE", "Sparsity", "sparsity", "table_period"]
