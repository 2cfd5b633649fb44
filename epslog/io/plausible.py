"""Whether a log's values look like what their names and units say: the checks that need only the log.

A unit mistake reads without an error (a time in ms is a valid time in
seconds, a velocity in deg/s a valid one in rad/s) and makes every estimate
wrong.  :func:`check_log` looks for the two a log can tell by itself, each a
:class:`~epslog.errors.PlausibilityWarning` that says what looks wrong and
the ``[channels]`` entry of the map that fixes it:

- the time (:class:`~epslog.errors.TimeUnitWarning`): an EPS log steps 0.1
  to 10 ms; a table whose time column steps about a second is a time in ms
  read as seconds (or in us, ns), one that steps below 10 us the reverse;
- the wheel velocity (:class:`~epslog.errors.WheelVelocityWarning`), where
  the log has ``steering_angle``: its integral over short windows is the
  angle's change over them; 57.3 times it is deg/s read as rad/s, 1/57.3
  rad/s read as deg/s (or an angle in deg read as rad), 9.55 rpm.  Without
  the angle (``epslog estimate`` reads only the estimator's channels): a
  wheel velocity faster than any steering wheel turns (:data:`WHEEL_MAX`).

The checks that need the plant (the motor velocity against ``r_m`` times
the shaft velocity) are in :mod:`epslog.references.plausible`.  Every check
runs on the sample of :func:`epslog.align.facts.sample_of` (16 pieces of
1024 consecutive samples), so that it costs the same on an hour's log as on
a minute's; :func:`epslog.io.read.log_from_source` runs them on every log
it reads.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import PlausibilityWarning, TimeUnitWarning, WheelVelocityWarning
from ..log import CANONICAL, Log
from ..units import UNITS as UNIT_TABLE
from ..units import unit_of_size

#: An EPS log's sample step [s]: 0.1 to 10 ms.
EPS_STEP = (1e-4, 1e-2)
#: A median time step outside these [s] (above 100 kHz, below 20 Hz) is no EPS log's: warned about.
STEP_LIMITS = (1e-5, 0.05)
#: Length of the windows over which the velocity checks compare integrals and changes [s].
WINDOW_S = 0.02
#: The two sides of a comparison must correlate at least this well for it to say anything (motion, not noise).
MIN_CORRELATION = 0.9
#: Fewest windows a comparison needs.
MIN_WINDOWS = 50
#: A ratio within this factor of 1 (either way) is no mistake.
AGREE = 1.25
#: How near a ratio must come to a unit's factor (relative) to be told as that unit.
UNIT_TOLERANCE = 0.15
#: A steering wheel turns slower than this [rad/s] (2900 deg/s) and less than this far from centre [rad].
WHEEL_MAX, ANGLE_MAX = 50.0, 25.0


def check_log(log: Log, sample: Sequence[Log] | None = None) -> list[PlausibilityWarning]:
    """The plausibility warnings of ``log`` (not issued: see :func:`issue`).

    Parameters
    ----------
    log : Log
        A log as :func:`~epslog.io.read_log` gives it; its metadata names
        the file's time column and each channel's source and unit.
    sample : sequence of Log, optional
        Pieces of consecutive samples to check on
        (:func:`~epslog.align.facts.sample_of` of ``log`` by default).
    """
    from ..align.facts import sample_of

    return log_warnings(sample_of(log) if sample is None else sample, log.metadata, source=log.source)


def log_warnings(sample: Sequence[Log], metadata: Mapping, *, source: str = "") -> list[PlausibilityWarning]:
    """The warnings of :func:`check_log` from a sample of the log, its metadata and its name.

    A time that looks wrong is the one warning: the velocities' checks,
    which integrate over its steps, would say nothing.
    """
    time = check_time(sample, metadata, source=source)
    if time is not None:
        return [time]
    found = check_wheel_velocity(sample, metadata, source=source)
    return [found] if found is not None else []


def issue(found: Sequence[PlausibilityWarning], log: Log | None = None) -> None:
    """Issue each warning of ``found`` and record its message in ``log.metadata["warnings"]``."""
    for w in found:
        warnings.warn(w, stacklevel=3)
        if log is not None:
            log.metadata.setdefault("warnings", []).append(str(w))


def _median_step(sample: Sequence[Log]) -> float | None:
    from ..align.facts import clock_facts

    return clock_facts([p.time for p in sample])[0]


def check_time(sample: Sequence[Log], metadata: Mapping, *, source: str = "") -> TimeUnitWarning | None:
    """A time column whose median step is no EPS log's (:data:`STEP_LIMITS`), read in the wrong unit.

    Only a table's time column is checked (``metadata["time"]["column"]``):
    the other formats time their samples themselves.  The unit suggested is
    the one that makes the step nearest 1 ms inside :data:`EPS_STEP`.
    """
    from ..align.facts import format_seconds

    time = metadata.get("time") or {}
    column, read = time.get("column"), UNIT_TABLE.get(time.get("unit") or "")
    if column is None or read is None or (metadata.get("time_base") or {}).get("mode") == "rate":
        return None
    step = _median_step(sample)
    if step is None or STEP_LIMITS[0] <= step <= STEP_LIMITS[1]:
        return None
    candidates = [u for u in UNIT_TABLE.values() if u.dimension == "time" and u is not read
                  and EPS_STEP[0] <= step * u.scale / read.scale <= EPS_STEP[1]]  # fmt: skip
    head = (f"{source}: " if source else "") + (
        f"the time (column '{column}', read in {read.name}) steps {format_seconds(step)} ({1 / step:.4g} Hz) where "
        "an EPS log steps 0.1 to 10 ms")  # fmt: skip
    if not candidates:
        return TimeUnitWarning(f"{head}: check the time column's unit", channel="time")
    best = min(candidates, key=lambda u: abs(math.log(step * u.scale / read.scale / 1e-3)))
    entry = map_entry("time", {"name": column, **time}, unit=best.name)
    return TimeUnitWarning(f"{head}: it looks like {best.name} read as {read.name}; {put(entry, metadata, 'time')}",
                           channel="time", advice=entry)  # fmt: skip


def window_integrals(piece: Log, name: str, h: int) -> np.ndarray:
    """``integral of x dt`` over each window of ``h`` steps of a piece of consecutive samples, shape (m - h,)."""
    t, x = piece.time, piece[name]
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))))
    return cum[h:] - cum[:-h]


def window_changes(piece: Log, name: str, h: int) -> np.ndarray:
    """``x[i + h] - x[i]`` over a piece of consecutive samples, shape (m - h,)."""
    x = piece[name]
    return x[h:] - x[:-h]


def window_steps(sample: Sequence[Log]) -> int | None:
    """The samples of a :data:`WINDOW_S` window at the sample's median step (``None``: too few samples)."""
    step = _median_step(sample)
    if step is None:
        return None
    return max(1, round(WINDOW_S / step))


def fitted_gain(y: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """``(g, r)``: the least-squares ``y ~ g x`` through zero and the correlation (about zero) of the two."""
    sxx, syy, sxy = float(x @ x), float(y @ y), float(x @ y)
    if not (sxx > 0 and syy > 0):
        return math.nan, 0.0
    return sxy / sxx, sxy / math.sqrt(sxx * syy)


def compared(sample: Sequence[Log], y, x) -> tuple[float, float, int]:
    """``(g, r, windows)`` of ``y(piece, h) ~ g x(piece, h)`` over the sample's windows (``nan`` where too few)."""
    h = window_steps(sample)
    ys, xs = [], []
    for piece in sample:
        if h is not None and len(piece) > h + 1:
            ys.append(y(piece, h))
            xs.append(x(piece, h))
    if not xs or sum(a.size for a in xs) < MIN_WINDOWS:
        return math.nan, 0.0, 0
    yy, xx = np.concatenate(ys), np.concatenate(xs)
    ok = np.isfinite(yy) & np.isfinite(xx)
    g, r = fitted_gain(yy[ok], xx[ok])
    return g, r, int(np.count_nonzero(ok))


def peak(sample: Sequence[Log], name: str) -> float:
    """The largest magnitude of a channel over the sample."""
    return max((float(np.nanmax(np.abs(p[name]))) for p in sample if len(p)), default=0.0)


def check_wheel_velocity(sample: Sequence[Log], metadata: Mapping, *, source: str = "") -> WheelVelocityWarning | None:
    """``wheel_velocity`` against the rate of change of ``steering_angle``, where the log has both.

    The velocity's integral over each :data:`WINDOW_S` window is fitted to
    the angle's change over it; a gain beyond :data:`AGREE` either way is
    told as the unit that explains it (of the velocity, or else of the
    angle, whichever leaves both within a steering wheel's
    :data:`WHEEL_MAX` and :data:`ANGLE_MAX`), or as a scale to check.
    """
    if not sample or "wheel_velocity" not in sample[0]:
        return None
    if "steering_angle" not in sample[0]:
        return check_wheel_speed(sample, metadata, source=source)
    g, r, _ = compared(sample, lambda p, h: window_integrals(p, "wheel_velocity", h),
                       lambda p, h: window_changes(p, "steering_angle", h))  # fmt: skip
    if not (abs(r) >= MIN_CORRELATION and math.isfinite(g)) or 1 / AGREE <= abs(g) <= AGREE:
        return None
    channels = metadata.get("channels") or {}
    w_info, a_info = channels.get("wheel_velocity") or {}, channels.get("steering_angle") or {}
    w_read, a_read = UNIT_TABLE.get(w_info.get("unit") or "rad/s"), UNIT_TABLE.get(a_info.get("unit") or "rad")
    size = abs(g)
    w_peak, a_peak = peak(sample, "wheel_velocity"), peak(sample, "steering_angle")
    w_fix = unit_of_size("angular velocity", w_read.scale / size, tolerance=UNIT_TOLERANCE)
    a_fix = unit_of_size("angle", a_read.scale * size, tolerance=UNIT_TOLERANCE)
    w_fits = w_fix is not None and w_peak / size <= WHEEL_MAX and a_peak <= ANGLE_MAX
    a_fits = a_fix is not None and a_peak * size <= ANGLE_MAX and w_peak <= WHEEL_MAX
    sign = " (and of the opposite sign)" if g < 0 else ""
    head = (f"{source}: " if source else "") + (
        f"wheel_velocity ({_where(w_info, w_read.name)}) is {size:.3g} times the rate of change of steering_angle"
        f" ({_where(a_info, a_read.name)}){sign}")  # fmt: skip
    if w_fits or (w_fix is not None and not a_fits):
        entry = map_entry("wheel_velocity", w_info, unit=w_fix.name)
        also = ""
        if a_fits:
            also = (f" (or, if wheel_velocity is right, steering_angle is in {a_fix.name}: "
                    f"{map_entry('steering_angle', a_info, unit=a_fix.name)})")  # fmt: skip
        return WheelVelocityWarning(f"{head}: it looks like {w_fix.name} read as {w_read.name}; "
                                    f"{put(entry, metadata, 'wheel_velocity')}{also}",
                                    channel="wheel_velocity", advice=entry)  # fmt: skip
    if a_fix is not None:
        entry = map_entry("steering_angle", a_info, unit=a_fix.name)
        return WheelVelocityWarning(f"{head}: steering_angle looks like {a_fix.name} read as {a_read.name}; "
                                    f"{put(entry, metadata, 'steering_angle')}",
                                    channel="steering_angle", advice=entry)  # fmt: skip
    entry = map_entry("wheel_velocity", w_info, scale=float(w_info.get("scale", 1.0)) / g)
    return WheelVelocityWarning(f"{head}: no unit explains it; check its unit and scale (a scale of {1 / g:.4g} "
                                f"makes them agree: {entry})", channel="wheel_velocity", advice=entry)  # fmt: skip


def check_wheel_speed(sample: Sequence[Log], metadata: Mapping, *, source: str = "") -> WheelVelocityWarning | None:
    """Without ``steering_angle``: a wheel velocity whose 99.9th percentile of magnitude is beyond :data:`WHEEL_MAX`.

    No steering wheel turns that fast; the unit suggested is deg/s where it
    brings the velocity within a steering wheel's, else rpm.  A wheel
    velocity too slow for its unit cannot be told from a slow manoeuvre.
    """
    values = np.abs(np.concatenate([p["wheel_velocity"] for p in sample]))
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    k = int(0.999 * (values.size - 1))
    fast = float(np.partition(values, k)[k])
    if fast <= WHEEL_MAX:
        return None
    info = (metadata.get("channels") or {}).get("wheel_velocity") or {}
    read = UNIT_TABLE.get(info.get("unit") or "rad/s")
    fixes = [u for u in (UNIT_TABLE["deg/s"], UNIT_TABLE["rpm"]) if u.scale < read.scale
             and fast * u.scale / read.scale <= WHEEL_MAX]  # fmt: skip
    head = (f"{source}: " if source else "") + (
        f"wheel_velocity ({_where(info, read.name)}) reaches {fast:.4g} rad/s, "
        f"where no steering wheel turns faster than {WHEEL_MAX:g} rad/s")  # fmt: skip
    if not fixes:
        return WheelVelocityWarning(f"{head}: check its unit and scale", channel="wheel_velocity")
    fix = fixes[0]
    entry = map_entry("wheel_velocity", info, unit=fix.name)
    return WheelVelocityWarning(f"{head}: it looks like {fix.name} read as {read.name} (then it reaches "
                                f"{fast * fix.scale / read.scale:.3g} rad/s); {put(entry, metadata, 'wheel_velocity')}",
                                channel="wheel_velocity", advice=entry)  # fmt: skip


def _where(info: Mapping, unit: str) -> str:
    """``column 'SWA_Speed', read in deg/s``."""
    label = info.get("source") or ""
    return f"{label}, read in {unit}" if label else f"read in {unit}"


def map_entry(channel: str, info: Mapping, *, unit: str | None = None, scale: float | None = None) -> str:
    """The ``[channels]`` line of ``channel``: ``wheel_velocity = { source = "SWA_Speed", unit = "deg/s" }``.

    ``info`` is what the read recorded of the channel (``Log.metadata["channels"][channel]``:
    its file name, unit, scale, offset, and the map's delay); ``unit`` and ``scale`` replace its own.
    """
    name = info.get("name") or channel
    unit = unit if unit is not None else info.get("unit")
    scale = scale if scale is not None else float(info.get("scale", 1.0))
    offset = float(info.get("offset", 0.0))
    parts = [f"source = {json.dumps(name)}"]
    if unit:
        parts.append(f"unit = {json.dumps(unit)}")
    if scale != 1.0:
        parts.append(f"scale = {scale:.6g}")
    if offset != 0.0:
        parts.append(f"offset = {offset:.6g}")
    if info.get("delay") and str(info.get("delay_from", "")).startswith("the channel map"):
        parts.append(f"delay = {float(info['delay']):.6g}")  # the map's own, kept [s]
    return f"{channel} = {{ {', '.join(parts)} }}"


def put(entry: str, metadata: Mapping, channel: str) -> str:
    """Where to write ``entry``: ``put ... in the [channels] of map.toml``, or in a new map naming every channel read."""
    mapping = metadata.get("mapping")
    if mapping:
        return f"put {entry} in the [channels] of {mapping}"
    others = [f"{c} = {json.dumps((metadata.get('channels') or {}).get(c, {}).get('name') or c)}"
              for c in CANONICAL[1:] if c in (metadata.get("channels") or {}) and c != channel]  # fmt: skip
    column = (metadata.get("time") or {}).get("column")
    if channel != "time" and column is not None:
        others.insert(0, f"time = {json.dumps(column)}")
    also = f" with the log's other channels as they are ({', '.join(others)})" if others else ""
    return f"put {entry} in the [channels] of a --map file{also}"
