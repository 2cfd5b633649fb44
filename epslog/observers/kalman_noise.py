"""What the Kalman methods take a channel's noise to be: the floor its quantisation and differencing set, and
the test of the filter's innovations against it.

``docs/kalman.md`` ("Noise levels") explains the model; in short:

* a channel quantised in steps ``q`` carries at least the noise of the
  rounding, ``q / sqrt(12)``;
* a velocity differenced from an angle of step ``a`` over a window ``w``
  is the difference of two quantised angles over ``w``: at least
  ``a / (w sqrt(6))``;
* ``q``, ``a`` and ``w`` come from the channel's ``[sensors.<channel>]``
  table where given (``resolution``, ``angle_resolution``, ``window``;
  :class:`~epslog.params.SensorParams`), else ``q`` is measured from the
  log, as the spacing of the channel's distinct values
  (:func:`quantisation_step`);
* the filter's normalised innovations squared (NIS), per channel and over
  windows of updates, must stay near 1: a channel whose windows run well
  above it over a good part of the log is one whose noise the model
  understates (:func:`inconsistent_channels`), and its noise is raised by
  what they show.

This module holds the arithmetic only (no filter passes); the passes and
the recovery are in :mod:`epslog.observers.kalman`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..numerics.stats import median
from ..params import SensorParams

#: Distinct values the quantisation step is measured from at most (a sample of the sorted distinct values).
STEP_VALUES = 100_000
#: Fraction of the gaps between distinct values that must be whole multiples of the step for it to be one.
STEP_LATTICE_FRACTION = 0.9
#: How close to a whole multiple of the step a gap must be (relative to the step).
STEP_LATTICE_TOLERANCE = 0.02
#: Distinct values closer than this (relative to the largest magnitude) are one level rounded two ways.
STEP_ROUNDING = 1e-9

#: Updates per window of the consistency test (at most; fewer on a short log, see :func:`nis_window`).
NIS_WINDOW = 500
#: Fewest updates per window.
NIS_MIN_WINDOW = 50
#: A window whose mean NIS exceeds this is out of bounds: on logs whose noise the model describes, the
#: windows stay below it (their mean is 1, a window of 500 white innovations has a spread of 0.06, and the
#: model's own misfit in fast transients adds a little).
NIS_BOUND = 2.0
#: Fraction of the windows out of bounds that makes a channel inconsistent ...
NIS_FRACTION = 0.10
#: ... and the fewest windows out of bounds that do (one window of a short log is a transient, not a sensor).
NIS_MIN_WINDOWS = 2
#: The quantile of the windows' NIS that the noise variance is raised by.
NIS_QUANTILE = 0.9


def quantisation_step(values: np.ndarray) -> float:
    """The step of the lattice a channel's values lie on [channel unit]; 0 if they lie on none.

    The distinct values of a quantised channel are whole multiples of its
    step (plus an offset), and the gaps between neighbouring distinct
    values are mostly one step: the step is the median gap, accepted if
    at least :data:`STEP_LATTICE_FRACTION` of the gaps are whole multiples
    of it (to :data:`STEP_LATTICE_TOLERANCE`).  A channel that was not
    quantised, or was resampled by interpolation after it was, has gaps of
    every size, and gets 0.  Distinct values closer than
    :data:`STEP_ROUNDING` of the largest magnitude are taken as one level
    (a difference of two quantised values rounds in several ways).

    Parameters
    ----------
    values : ndarray, shape (n,)
        The channel's samples (finite).
    """
    distinct = np.unique(values)
    if distinct.size < 2:
        return 0.0
    gaps = np.diff(distinct)
    if gaps.size > STEP_VALUES:  # evenly spread gaps: the same median and lattice for any real channel
        gaps = gaps[:: gaps.size // STEP_VALUES]
    # one level computed in different ways (k q - j q in floating point) is one level
    scale = float(np.max(np.abs(distinct[[0, -1]])))
    gaps = gaps[gaps > STEP_ROUNDING * scale]
    if gaps.size == 0:
        return 0.0
    step = median(gaps)
    if not step > STEP_ROUNDING * scale:
        return 0.0
    ratio = gaps / step
    whole = np.abs(ratio - np.round(ratio)) <= STEP_LATTICE_TOLERANCE
    return float(step) if np.count_nonzero(whole) >= STEP_LATTICE_FRACTION * gaps.size else 0.0


def noise_floor(sensor: SensorParams, *, measured_step: float, sample_step: float) -> float:
    """The least standard deviation a channel's noise can have [channel unit].

    ``sqrt(noise^2 + q^2 / 12)`` for a channel of resolution ``q`` and
    sensor noise ``noise`` (either term zero where unknown); for a velocity
    differenced from an angle of step ``a`` over ``w`` seconds the rounding
    term is the larger of ``q^2 / 12`` and ``2 (a / w)^2 / 12``, the
    variance of the difference of two independently rounded angles over
    ``w``.

    Parameters
    ----------
    sensor : SensorParams
        The channel's ``[sensors.<channel>]`` table (a plain one where absent).
    measured_step : float
        The step measured from the log (:func:`quantisation_step`), used
        where ``sensor.resolution`` is not given.
    sample_step : float
        The channel's sample step [s]: the window of an angle's difference
        where ``sensor.window`` is not given.
    """
    q = sensor.resolution if sensor.resolution is not None else measured_step
    rounding = q * q / 12.0
    if sensor.angle_resolution is not None:
        w = sensor.window if sensor.window is not None else sample_step
        rounding = max(rounding, 2.0 * (sensor.angle_resolution / w) ** 2 / 12.0)
    noise = sensor.noise if sensor.noise is not None else 0.0
    return math.sqrt(noise * noise + rounding)


def nis_window(updates: int) -> int:
    """Updates per window of the consistency test for a pass of ``updates`` updates.

    :data:`NIS_WINDOW`, or an eighth of a shorter pass (at least
    :data:`NIS_MIN_WINDOW`), so that a short log still has windows to compare.
    """
    return int(min(NIS_WINDOW, max(NIS_MIN_WINDOW, updates // 8)))


@dataclass(frozen=True)
class Inconsistency:
    """A channel whose innovations the noise model understates.

    Attributes
    ----------
    channel : int
        0 for y1 (``wheel_velocity``), 1 for y2 (``torsion_bar_torque``).
    fraction : float
        Fraction of the windows whose mean NIS exceeded :data:`NIS_BOUND`.
    factor : float
        The :data:`NIS_QUANTILE` quantile of the windows' mean NIS: what the
        channel's noise variance is multiplied by.
    """

    channel: int
    fraction: float
    factor: float


def inconsistent_channels(windows) -> list[Inconsistency]:
    """The channel at fault: of those whose windowed NIS runs above :data:`NIS_BOUND` in more than
    :data:`NIS_FRACTION` of the windows (and in :data:`NIS_MIN_WINDOWS` at least), the one that runs highest
    (an empty list if none does).

    One at a time, because a channel whose noise is understated drags the
    other's innovations out too (the filter follows its noise, and
    predicts the other channel from it): the other is tested again once
    the first is mended.

    Parameters
    ----------
    windows : sequence of two ndarray (or an ndarray of shape (2, w))
        The mean NIS of y1 and of y2 over each (full) window of its updates;
        non-finite entries (a diverged pass) count as out of bounds.
    """
    found = []
    for channel, w in enumerate(windows):
        w = np.asarray(w, dtype=np.float64)
        if w.size == 0:
            continue
        w = np.where(np.isfinite(w), w, np.inf)
        above = int(np.count_nonzero(w > NIS_BOUND))
        out = above / w.size
        if out > NIS_FRACTION and above >= NIS_MIN_WINDOWS:
            factor = float(np.quantile(w, NIS_QUANTILE))
            factor = factor if math.isfinite(factor) else float(np.max(w[np.isfinite(w)], initial=1e6))
            found.append(Inconsistency(channel=channel, fraction=out, factor=max(factor, NIS_BOUND)))
    return [max(found, key=lambda f: f.factor)] if found else []


#: Relative deviation of a declared differencing window from the sample step up to which they are one.
WINDOW_TOLERANCE = 0.1


def differenced_angle(values: np.ndarray, sensor: SensorParams, *, sample_step: float) -> tuple[float, float] | None:
    """``(a, w)`` where ``values`` is a velocity differenced from an angle of step ``a`` [rad] over ``w`` [s], a
    whole number of sample steps; ``None`` where it is not.

    The channel's ``[sensors]`` table says so where it gives an
    ``angle_resolution`` (and a ``window`` of whole sample steps, or none:
    one); else the values do: quantised in steps ``q`` (so ``a = q w``), with the noise of a difference over
    ``m`` samples (:func:`found_window`), or of one over one sample by both
    :func:`~epslog.numerics.differencing.one_sample_ratios` below
    :data:`~epslog.numerics.differencing.ONE_SAMPLE_RATIO` (on the values
    whole, 64 or more of them).
    """
    if sensor.angle_resolution is not None:
        w = sensor.window if sensor.window is not None else sample_step
        m = round(w / sample_step)
        return (float(sensor.angle_resolution), float(w)) if m >= 1 and abs(w - m * sample_step) <= WINDOW_TOLERANCE * sample_step else None
    q = quantisation_step(values)
    if not q > 0:
        return None
    found = found_window(values, sample_step=sample_step, step=q)
    if found is not None:
        return found
    from ..numerics.differencing import ONE_SAMPLE_RATIO, one_sample_ratios

    one = max(one_sample_ratios([values], least=0)) < ONE_SAMPLE_RATIO
    return (q * sample_step, float(sample_step)) if one else None


def found_window(values: np.ndarray, *, sample_step: float, step: float | None = None) -> tuple[float, float] | None:
    """``(a, w)`` where the noise of ``values`` (consecutive samples) shows a velocity differenced from an angle
    of step ``a`` [rad] over ``w`` [s] of ``m`` sample steps (:func:`epslog.numerics.differencing.difference_window`,
    on the pieces a channel's facts are measured on: :func:`epslog.align.facts.chunks_of`); ``None`` where it
    does not, or the values are not quantised.

    ``step``: the values' quantisation step where already measured
    (:func:`quantisation_step`; else it is measured on the same pieces);
    the angle's is ``a = step m h``.
    """
    from ..align.facts import chunks_of
    from ..numerics.differencing import angle_step, difference_window

    pieces = [values[p] for p in chunks_of(values.size)]
    m = difference_window(pieces)
    if m is None:
        return None
    q = quantisation_step(np.concatenate(pieces)) if step is None else step
    return (angle_step(q, m, sample_step), m * sample_step) if q > 0 else None
