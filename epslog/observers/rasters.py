"""Samples that a file resampled: the raster a channel's values really came on, found in the values themselves.

An export tool writes a CAN recording on one fine raster (1 ms) by
interpolating each message's samples linearly, or by holding each until
the next.  Either way the file's values between two of the channel's own
samples are not measurements: a linearly interpolated stretch is a
straight line, a held one a constant, and neither carries noise of its
own.  A noise fit that reads them as samples sees a perfect sensor, and a
filter that takes them as independent measurements trusts ten copies of
one.  So the Kalman methods look for the raster first
(:func:`resampled_inputs`) and, where a channel's values lie on one coarser
than the file's, take the samples it was made from, rebuilt:

* **held**: the values change only at instants a whole number of periods
  apart; each change is a sample, taken at the middle of the step it
  appeared in (it came somewhere within it), and a period without a change
  is a sample that repeated the value before;
* **linear**: the slope is constant but at the kinks, a whole
  number of periods apart; the sample behind a kink between two instants
  of the file is where the straight lines on either side meet (within that
  step), its value on those lines; a period without a kink is a sample on
  the line.

A channel is taken as resampled only when its changes or kinks keep to one
raster of at least :data:`MIN_PERIOD` steps of the file and the samples
rebuilt, resampled again the same way, give back the file's values.  A
channel sampled at the file's rate, quantised or not, has changes and
kinks at no raster, and is left as it is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .clocks import INPUTS

#: The fewest steps of the file a raster spans (a coarser raster than that is looked for).
MIN_PERIOD = 4
#: Steps of the file the screen reads (from the middle of the log) before looking further.
SCREEN_SAMPLES = 20_000
#: Fraction of the file's steps that must be flat (held: no change; linear: no kink) to look for a raster.
FLAT_FRACTION = 0.5
#: Fraction of the spacings between changes (or kinks) that must be whole numbers of periods.
RASTER_FRACTION = 0.9
#: Fewest changes (or kinks) a raster is found from.
MIN_KNOTS = 20
#: How far from a whole number of periods (in steps of the file) a spacing of knots may be, for periods under 8.
KNOT_SLACK = 0.25
#: Most periods without a change (or kink) filled with samples: a longer stretch may be a message lost (the
#: export drew its line across), and is left as it is.
MAX_FILL = 50
#: Fraction of the file's values that the rebuilt samples must give back.
REBUILT_FRACTION = 0.99
#: Relative tolerance of "given back" (of the channel's largest magnitude, times 1000).
RELATIVE_TOLERANCE = 1e-9
#: A change of slope below this fraction of the largest slope is rounding (of a 6 h log's times: 5e-9), not a kink.
SLOPE_TOLERANCE = 1e-6


def resampled_inputs(time: np.ndarray, wheel_velocity, torsion_bar_torque, motor_torque,
                     restarts: Sequence[int] = ()) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """The inputs whose values the file resampled from a coarser raster: name to the rebuilt ``(time, values)``.

    Empty for a log whose inputs were sampled at its own rate (the screen
    on :data:`SCREEN_SAMPLES` steps settles that without reading further).
    """
    out = {}
    for name, values in zip(INPUTS, (wheel_velocity, torsion_bar_torque, motor_torque)):
        found = rebuilt_samples(time, np.asarray(values, dtype=np.float64), restarts=restarts)
        if found is not None:
            out[name] = found
    return out


def screen(time: np.ndarray, values: np.ndarray) -> tuple[str, ...]:
    """How the middle of ``values`` may have been resampled: ``"hold"`` where most steps are flat, ``"linear"``
    where most second differences are; empty where neither (a channel sampled at the file's rate)."""
    n = values.shape[0]
    if n < 4 * MIN_KNOTS:
        return ()
    a = max(0, n // 2 - SCREEN_SAMPLES // 2)
    x, t = values[a : a + SCREEN_SAMPLES], time[a : a + SCREEN_SAMPLES]
    kinds = ("hold",) if np.mean(np.diff(x) == 0.0) >= FLAT_FRACTION else ()
    return kinds + (("linear",) if np.mean(~_kinked(t, x)) >= FLAT_FRACTION else ())


def rebuilt_samples(time: np.ndarray, values: np.ndarray, *, restarts: Sequence[int] = ()):
    """The samples a resampled channel was made from, ``(time, values)``, or ``None`` where it was not resampled."""
    kinds = screen(time, values)
    if not kinds:
        return None
    tol = RELATIVE_TOLERANCE * max(float(np.max(np.abs(values))), 1e-300)
    for kind in kinds:
        hold = kind == "hold"
        kinked = None if hold else _kinked(time, values)
        knots = np.flatnonzero(np.diff(values) != 0.0) + 1 if hold else _kink_clusters(kinked)
        if knots.size < MIN_KNOTS:
            continue
        t_k, v_k = _held_knots(time, values, knots) if hold else _linear_knots(time, values, knots, kinked)
        period = _raster((t_k - time[0]) / float(np.median(np.diff(time))))
        if period is None:
            continue
        t_s, v_s = _filled(time, values, t_k, v_k, knots, period, restarts, hold=hold, tol=1e3 * tol)
        again = _resample(time, t_s, v_s, hold=hold)
        inside = (time >= t_s[0]) & (time <= t_s[-1])
        if np.mean(np.abs(again[inside] - values[inside]) <= 1e3 * tol) >= REBUILT_FRACTION:
            return t_s, v_s
    return None


def _kinked(time: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Where the slope changes, shape (n - 2,): entry ``i`` for the slopes into and out of instant ``i + 1``.

    A change below :data:`SLOPE_TOLERANCE` of the largest slope is the
    rounding of the file's times and values, not a kink.
    """
    slope = np.diff(values) / np.diff(time)
    change = np.abs(np.diff(slope))
    return change > SLOPE_TOLERANCE * max(float(np.max(np.abs(slope))), 1e-300)


def _kink_clusters(kinked: np.ndarray) -> np.ndarray:
    """The first index of each run of kinks (a kink shows in one or two neighbouring slope changes)."""
    kink = np.flatnonzero(kinked)
    if kink.size == 0:
        return kink
    starts = np.concatenate(([True], np.diff(kink) > 1))
    return kink[starts]


def _raster(positions: np.ndarray) -> int | None:
    """The period (in steps of the file) that the spacings of the knots at ``positions`` keep to, or ``None``.

    ``positions``: the knots' instants in steps of the file from its start
    (a kink between two instants of the file is between two whole numbers).
    The longest period of which :data:`RASTER_FRACTION` of the spacings are
    whole multiples (within one step, for periods of 8 steps or more: the
    jitter of a sample's instant; within :data:`KNOT_SLACK` for shorter
    ones), tried from the shortest common spacing down: a quantised channel
    repeats its value often, so that most spacings span several periods.
    Positions rather than the indices of the file's instants: a sample that
    comes close to an instant of a jittered file falls on either side of
    it, and its index moves by one where its instant moves by microseconds.
    """
    if positions.size < MIN_KNOTS:
        return None
    gaps = np.diff(positions)
    longest = int(np.rint(np.quantile(gaps, 0.05)))
    for period in range(longest, MIN_PERIOD - 1, -1):
        slack = 1 if period >= 8 else KNOT_SLACK
        off = np.abs(gaps - period * np.maximum(np.round(gaps / period), 1))
        if np.mean(off <= slack) >= RASTER_FRACTION:
            return period
    return None


def _held_knots(time, values, knots):
    """Each change of a held channel: a sample at the middle of the step it appeared in."""
    return 0.5 * (time[knots - 1] + time[knots]), values[knots]


def _linear_knots(time, values, clusters, kinked):
    """Each kink of an interpolated channel: where the lines on either side meet, within the step it lies in.

    A kink that shows in one second difference lies on an instant of the
    file (``c + 1``); one that shows in two lies between ``c + 1`` and
    ``c + 2``, where the line through ``c, c + 1`` meets the line through
    ``c + 2, c + 3``.
    """
    n = values.shape[0]
    c = clusters
    between = np.zeros(c.size, dtype=bool)
    ok = c + 3 < n
    between[ok] = kinked[c[ok] + 1]
    t_k, v_k = time[c + 1].copy(), values[c + 1].copy()
    b = c[between]
    ta, tb, tc, td = time[b], time[b + 1], time[b + 2], time[b + 3]
    sa = (values[b + 1] - values[b]) / (tb - ta)
    sb = (values[b + 3] - values[b + 2]) / (td - tc)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = (values[b + 2] - values[b + 1] - sb * tc + sa * tb) / (sa - sb)
    tau = np.where(np.isfinite(tau), np.clip(tau, tb, tc), 0.5 * (tb + tc))
    t_k[between], v_k[between] = tau, values[b + 1] + sa * (tau - tb)
    return t_k, v_k


def _filled(time, values, t_k, v_k, knots, period, restarts, *, hold: bool, tol: float):
    """The knots with the samples of the periods between them that showed none, never across a restart.

    Up to :data:`MAX_FILL` of them in a row (a longer stretch may be a
    message lost, the export's line drawn across); where a linear export's
    values stay constant over the stretch, any number (a quantised channel
    that sat on one level: its messages repeated the value, and a line
    drawn across a lost message on a channel that moves is not flat).  On
    the same terms, the samples before the first knot and after the last,
    back to the start of the segment and on to its end.  Constant: within
    ``tol`` (the rounding of the file's times and values).
    """
    r = np.asarray(sorted(restarts), dtype=np.int64)
    gaps = np.diff(knots)
    missing = np.rint(gaps / period).astype(np.int64) - 1
    across = np.searchsorted(r, knots[1:], side="right") > np.searchsorted(r, knots[:-1], side="right")
    flat = np.zeros(missing.size, dtype=bool)
    if not hold:
        long = np.flatnonzero(missing > MAX_FILL)
        flat[long] = [_constant(values[knots[j] + 2 : knots[j + 1] + 2], tol) for j in long]
    missing[((missing > MAX_FILL) & ~flat) | across] = 0
    missing = np.maximum(missing, 0)
    lead, trail = _edges(time, values, t_k, knots, period, r, hold=hold, tol=tol)
    if not np.any(missing) and lead.size == 0 and trail.size == 0:
        return t_k, v_k
    t_out, v_out = [lead, t_k[:1]], [_values_at(time, values, lead, hold=hold), v_k[:1]]
    for j in range(t_k.size - 1):
        m = int(missing[j])
        if m:
            frac = np.arange(1, m + 1) / (m + 1)
            t_out.append(t_k[j] + frac * (t_k[j + 1] - t_k[j]))
            v_out.append(np.full(m, v_k[j]) if hold else v_k[j] + frac * (v_k[j + 1] - v_k[j]))
        t_out.append(t_k[j + 1 : j + 2])
        v_out.append(v_k[j + 1 : j + 2])
    t_out.append(trail)
    v_out.append(_values_at(time, values, trail, hold=hold))
    return np.concatenate(t_out), np.concatenate(v_out)


def _constant(part: np.ndarray, tol: float) -> bool:
    """Whether the values ``part`` are all one within ``tol`` (and there are some)."""
    return bool(part.size > 0 and float(np.max(part) - np.min(part)) <= tol)


def _edges(time, values, t_k, knots, period, restarts, *, hold: bool, tol: float):
    """The raster's instants before the first knot and after the last, within their segments: up to
    :data:`MAX_FILL` of them, every one where a linear export's values stay constant there."""
    n = time.shape[0]
    step = period * float(np.median(np.diff(time)))
    before, after = restarts[restarts <= knots[0]], restarts[restarts > knots[-1]]
    lo, hi = (int(before[-1]) if before.size else 0), (int(after[0]) if after.size else n)
    # the file's values on the line (or level) before the first knot and after the last
    head = values[lo : knots[0]] if hold else values[lo : knots[0] + 2]
    tail = values[knots[-1] : hi] if hold else values[knots[-1] + 2 : hi]
    out = []
    for part, span, sign in ((head, t_k[0] - time[lo], -1.0), (tail, time[hi - 1] - t_k[-1], 1.0)):
        count = max(int(np.floor(span / step + 1e-6)), 0)
        if hold or not _constant(part, tol):
            count = min(count, MAX_FILL)
        j = np.arange(count, 0, -1) if sign < 0 else np.arange(1, count + 1)
        out.append((t_k[0] if sign < 0 else t_k[-1]) + sign * j * step)
    return out[0], out[1]


def _values_at(time, values, t, *, hold: bool):
    """The file's values at the instants ``t`` of samples it resampled: on its line, or the one held from them."""
    if t.size == 0:
        return np.zeros(0)
    if hold:
        return values[np.minimum(np.searchsorted(time, t, side="left"), time.shape[0] - 1)]
    return np.interp(t, time, values)


def _resample(time, t_s, v_s, *, hold: bool):
    """The samples resampled onto ``time`` the way the file was (held, or linearly interpolated)."""
    if hold:
        i = np.searchsorted(t_s, time, side="right") - 1
        return v_s[np.maximum(i, 0)]
    return np.interp(time, t_s, v_s)
