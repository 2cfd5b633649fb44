"""The estimators' inputs where they came on clocks of their own: held onto the log's time base, and said so.

A log whose inputs came in messages of their own (:attr:`Log.recorded
<epslog.log.Log.recorded>`) is on one time base only after a reader's
alignment resampled them.  The methods that take each sample at its own
instant (their entry's :attr:`~epslog.observers.methods.Method.own_clocks`)
read the samples as they came; the others run on the log's time base with
each input *held* from one of its samples to the next
(:func:`held_inputs`), as an ECU holds the last message it received,
rather than interpolated (an interpolated value mixes in the sample after
it, which the ECU does not have yet).  :func:`clock_note` says in one line
which of the two a run does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..numerics.stats import median

#: The three inputs of every estimator, in the order the runners take them.
INPUTS = ("wheel_velocity", "torsion_bar_torque", "motor_torque")


def recorded_inputs(recorded: Mapping | None) -> dict:
    """The entries of ``recorded`` that are estimator inputs (:data:`INPUTS`)."""
    return {k: recorded[k] for k in INPUTS if recorded and k in recorded}


def hold(time: np.ndarray, samples: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``samples`` (times [s], values) held onto ``time``: at each instant the last sample at or before it.

    An instant before the first sample takes the first (the aligned span
    starts where every channel has begun, so this is the first instant at
    most).
    """
    t, v = samples
    i = np.searchsorted(t, time, side="right") - 1
    return np.ascontiguousarray(v[np.maximum(i, 0)], dtype=np.float64)


def held_inputs(time, wheel_velocity, torsion_bar_torque, motor_torque, recorded: Mapping | None):
    """The three inputs on ``time``, each recorded one held from its own samples (the others as they are)."""
    own = recorded_inputs(recorded)
    values = dict(zip(INPUTS, (wheel_velocity, torsion_bar_torque, motor_torque)))
    return tuple(hold(np.asarray(time, dtype=np.float64), own[k]) if k in own else values[k] for k in INPUTS)


def _ms(step: float) -> str:
    return f"{1e3 * step:.3g} ms"


def clock_note(time: np.ndarray, samples: Mapping | None, *, method: str, own_clocks: bool,
               resampled: bool = False) -> str | None:  # fmt: skip
    """One line on how ``method`` takes inputs that came on clocks of their own; ``None`` for a log on one clock.

    ``samples``: the inputs' own samples (:attr:`Log.recorded
    <epslog.log.Log.recorded>`, or, with ``resampled``, those rebuilt from
    the rasters of a file that resampled them,
    :func:`epslog.observers.rasters.resampled_inputs`).  ``inputs on their
    own clocks (10 ms, 10 ms, 1 ms): kalman takes each sample at its own
    instant`` (the inputs' median steps, in the order of :data:`INPUTS`,
    those on the log's time base at its step), ``inputs resampled by the
    file from rasters of their own (...): ...``, or ``observers on the 1 ms
    grid, inputs held``.
    """
    own = recorded_inputs(samples)
    if not own:
        return None
    grid = median(np.diff(time)) if np.size(time) > 1 else float("nan")
    if not own_clocks:
        return f"observers on the {_ms(grid)} grid, inputs held"
    steps = [median(np.diff(own[k][0])) if k in own and own[k][0].size > 1 else grid for k in INPUTS]
    where = "resampled by the file from rasters of their own" if resampled else "on their own clocks"
    return f"inputs {where} ({', '.join(_ms(h) for h in steps)}): {method} takes each sample at its own instant"
