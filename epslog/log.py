"""The in-memory log every reader returns.

A :class:`Log` is a set of channels as float64 arrays in SI units on one time
base (seconds, strictly increasing).  Canonical channel names:

=====================  ========  ==========================================
name                   unit      meaning
=====================  ========  ==========================================
``time``               s         sample time
``wheel_velocity``     rad/s     steering-wheel angular velocity, y1
``torsion_bar_torque`` Nm        torque-sensor signal, y2 = k_s (phi_s - phi_t)
``motor_torque``       Nm        motor torque at the motor shaft, T_m
``rack_force``         N         rack force sensor (optional reference)
``motor_velocity``     rad/s     motor shaft velocity (optional reference)
``steering_angle``     rad       steering-wheel angle (optional)
``driver_torque``      Nm        driver torque, ground truth (simulation)
``shaft_velocity``     rad/s     intermediate-shaft velocity, ground truth (simulation)
``rack_force_true``    N         rack force, ground truth (simulation)
=====================  ========  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ChannelError, DataError, did_you_mean

REQUIRED = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
OPTIONAL = ("rack_force", "motor_velocity", "steering_angle", "driver_torque", "shaft_velocity", "rack_force_true")
CANONICAL = ("time", *REQUIRED, *OPTIONAL)
UNITS = {
    "time": "s",
    "wheel_velocity": "rad/s",
    "torsion_bar_torque": "Nm",
    "motor_torque": "Nm",
    "rack_force": "N",
    "motor_velocity": "rad/s",
    "steering_angle": "rad",
    "driver_torque": "Nm",
    "shaft_velocity": "rad/s",
    "rack_force_true": "N",
}
#: What each canonical channel is, in a few words (the comments of the files that copy a log's channels).
DESCRIPTIONS = {
    "time": "sample time",
    "wheel_velocity": "steering-wheel angular velocity y1",
    "torsion_bar_torque": "torsion-bar torque y2 (torque sensor)",
    "motor_torque": "motor torque T_m at the motor shaft",
    "rack_force": "rack force sensor",
    "motor_velocity": "motor shaft velocity",
    "steering_angle": "steering-wheel angle",
    "driver_torque": "driver torque T_d, ground truth",
    "shaft_velocity": "intermediate-shaft velocity omega_t, ground truth",
    "rack_force_true": "rack force F, ground truth",
}


@dataclass(eq=False)
class Log:
    """Channels on one time base.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s], float64, strictly increasing.
    channels : dict of str to ndarray, each shape (n,)
        Channel values, float64, SI units, keyed by canonical name (other
        channels of the file may be kept under their own names).
    source : str
        Where the log came from (a path, or a description for simulated logs).
    metadata : dict
        Free-form facts about the log (scenario, seed, ...), JSON-serialisable.
    restarts : tuple of int
        Sample indices after a gap in the recording, where the observers
        restart from their initial state instead of integrating across.
    recorded : dict of str to (ndarray, ndarray)
        The channels that came on clocks of their own, as they were
        recorded: name to ``(time, values)`` (times [s] on the axis of
        ``time``, values in SI units, each shape (m,)), for every channel
        that was resampled onto ``time`` from samples of its own (a CAN
        message's); empty where every channel was sampled at ``time``
        itself.  An estimator that takes each sample at its own instant
        reads them rather than the resampled values.
    """

    time: np.ndarray
    channels: dict[str, np.ndarray]
    source: str = "<memory>"
    metadata: dict = field(default_factory=dict)
    restarts: tuple[int, ...] = ()
    recorded: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.time = np.ascontiguousarray(self.time, dtype=np.float64)
        n = self.time.shape[0]
        for name, values in list(self.channels.items()):
            values = np.ascontiguousarray(values, dtype=np.float64)
            if values.shape != (n,):
                raise ValueError(f"channel {name!r} has shape {values.shape}, time has ({n},)")
            self.channels[name] = values

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def __contains__(self, name: str) -> bool:
        return name in self.channels

    def __getitem__(self, name: str) -> np.ndarray:
        """The channel ``name``; :class:`ChannelError` names the nearest existing ones."""
        try:
            return self.channels[name]
        except KeyError:
            raise ChannelError(
                f"{self.source}: no channel '{name}'{did_you_mean(name, self.channels)}"
                + ("" if self.channels else " (the log has no channels)")
            ) from None

    def require(self, *names: str) -> None:
        """Raise :class:`ChannelError` for the first of ``names`` that is missing."""
        missing = [name for name in names if name not in self.channels]
        if missing:
            first = missing[0]
            raise ChannelError(
                f"{self.source}: missing required channel '{first}'"
                f"{did_you_mean(first, self.channels)}"
                + (f" (also missing: {', '.join(missing[1:])})" if len(missing) > 1 else "")
            )

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.time[-1] - self.time[0]) if len(self) else 0.0

    def gaps(self) -> list[tuple[float, float]]:
        """The gaps before the log's restarts, ``(start, end)`` [s]: the last sample before each and its own."""
        n = len(self)
        return [(float(self.time[r - 1]), float(self.time[r])) for r in self.restarts if 0 < r < n]

    def to_pandas(self):
        """The log as a ``pandas.DataFrame`` indexed by ``time`` [s], a column per channel.

        Units (SI, those of :data:`UNITS` for the canonical channels) are in
        ``DataFrame.attrs["units"]``; the restarts (the rows after gaps) in
        ``DataFrame.attrs["restarts"]``.
        """
        import pandas as pd

        frame = pd.DataFrame(dict(self.channels), index=pd.Index(self.time, name="time"))
        frame.attrs["units"] = {"time": "s", **{k: UNITS[k] for k in self.channels if k in UNITS}}
        frame.attrs["restarts"] = list(self.restarts)
        frame.attrs["source"] = self.source
        return frame


#: Largest magnitude of a measured signal [SI]: far beyond any sensor of a steering system (forces of 1e5 N,
#: velocities of 1e3 rad/s), and small enough that squares and sums of such values stay finite.
MAX_SIGNAL = 1e15


def check_finite(values: np.ndarray, *, source: str, channel: str, what: str, offset: int = 0,
                 hint: str = "", limit: float | None = None) -> None:  # fmt: skip
    """A :class:`DataError` naming the first non-finite value (``offset``: the row of ``values[0]``, 0-based).

    ``hint``, if given, follows the message after a semicolon (what to check).
    ``limit``: values beyond it in magnitude are refused too (a corrupt
    sample such as ``1e308``, whose square would overflow every metric).
    """
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise DataError(
            f"{source}: {what} '{channel}', row {int(bad[0]) + 1 + offset}: "
            f"{'missing value' if np.isnan(values[bad[0]]) else repr(float(values[bad[0]]))} "
            f"({bad.size} non-finite value{'s' if bad.size > 1 else ''} in all)" + (f"; {hint}" if hint else "")
        )
    if limit is not None:
        big = np.flatnonzero(np.abs(values) > limit)
        if big.size:
            raise DataError(f"{source}: {what} '{channel}', row {int(big[0]) + 1 + offset}: {float(values[big[0]])!r} "
                            f"is beyond any sensor's range (|value| up to {limit:g} in SI units; {big.size} such "
                            f"value{'s' if big.size > 1 else ''} in all)")  # fmt: skip


def gaps_line(gaps) -> str:
    """One line on a log's gaps, ``(start, end)`` pairs [s] (empty without any): how many, the longest, and what
    the estimators do there."""
    if not gaps:
        return ""
    a, b = max(gaps, key=lambda g: g[1] - g[0])
    n = len(gaps)
    return (f"{n} gap{'s' if n > 1 else ''} in the log's time (the longest {b - a:.6g} s, from t = {a:.6g} s): "
            f"the estimators restart after {'each' if n > 1 else 'it'}")
