"""The reference signals a log provides to validate the observers against (:func:`build_references`).

A testbed has no driver-torque sensor, but section V of the paper shows how
to get a reference anyway (see ``docs/model.md``):

Where a log carries ground truth (a simulation's ``driver_torque``,
``rack_force_true`` and ``shaft_velocity`` channels, or a measured driver
torque), that is the reference, and the testbed's own reference is built as
well and reported beside it under its own name, so that the figures a
testbed without the truth would see stay visible:

``driver_torque``
    The log's ``driver_torque`` channel where it has one; otherwise the
    reconstruction from eq. (1a) and the torque sensor, ``T_d_ref = J_s *
    d(omega_s)/dt + d_s * omega_s + y2``, with the derivative of the wheel
    velocity ``y1 = omega_s`` taken offline without phase lag by a
    Savitzky-Golay differentiator (:func:`savgol_derivative`).  Beside the
    channel: ``driver_torque_1a``, the reconstruction.
``rack_force``
    ``rack_force_true`` where the log has it, else the rack force sensor,
    channel ``rack_force``.  Beside the truth: ``rack_force_sensor``.
``shaft_velocity``
    The ``shaft_velocity`` channel where the log has it, else
    ``motor_velocity / r_m``.  Beside the truth: ``shaft_velocity_motor``.

The Savitzky-Golay differentiator fits a polynomial of degree ``polyorder``
(default 3) by least squares over a centred window of
:data:`~epslog.references.settings.DEFAULT_DERIV_WINDOW` = 40 ms (41 samples at 1 kHz; the odd number of samples nearest to the
window at the log's median sample rate, at least ``polyorder + 2``) and
takes its slope at the centre: symmetric, so no phase lag.  The wheel
velocity and the torque-sensor signal in the other two terms pass through
the same fit (its value at the centre), so that ``T_d_ref`` is the (1a)
expression seen through one zero-phase filter.  The window is wide enough
to average out the sensors' noise and quantisation (the derivative
amplifies the wheel velocity's; the torque sensor's would pass straight
through) and short against the driver's neuromuscular lag (about 50 ms): on
the shipped simulated logs ``T_d_ref`` stays within 0.35 % of the peak
driver torque of the ground truth (0.7 % without smoothing the other two
terms).  Both are overridable.  The log is filtered piecewise between its
restarts (gaps), never across one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..log import Log
from ..params import Params
from ..quantities import BESIDE
from .savgol import savgol_derivative, savgol_smooth, window_samples
from .settings import DEFAULT_DERIV_ORDER, DEFAULT_DERIV_WINDOW


@dataclass(frozen=True, kw_only=True)
class Reference:
    """One reference signal.

    Attributes
    ----------
    quantity : str
        ``driver_torque``, ``shaft_velocity`` or ``rack_force``.
    values : ndarray, shape (n,)
        The reference on the log's time base, SI unit.
    unit : str
        Its unit.
    source : str
        Where it comes from, for the output (``"rack_force sensor"``, ...).
    channel : str or None
        The log channel it is (or is computed from) for error messages.
    truth : bool
        Whether it is ground truth (a simulation's, or a measured driver
        torque), not one of the testbed's own references.
    """

    quantity: str
    values: np.ndarray
    unit: str
    source: str
    channel: str | None = None
    truth: bool = False


@dataclass(frozen=True, kw_only=True)
class DerivativeSettings:
    """The Savitzky-Golay differentiator actually used.

    Attributes
    ----------
    window_s : float
        Window length asked for [s].
    window : int
        Window length used [samples], odd.
    polyorder : int
        Degree of the fitted polynomial.
    rate_hz : float
        Median sample rate of the log [Hz], from which ``window`` follows.
    """

    window_s: float
    window: int
    polyorder: int
    rate_hz: float

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"method": "Savitzky-Golay", "window_s": self.window_s, "window_samples": self.window,
                "polyorder": self.polyorder, "rate_hz": self.rate_hz}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class References:
    """The references a log provides.

    Attributes
    ----------
    references : dict of str to Reference
        By quantity, those the log has.
    missing : dict of str to str
        By quantity, why there is no reference.
    beside : dict of str to Reference
        The testbed references of the quantities whose reference is ground
        truth, under the names ``driver_torque_1a``, ``rack_force_sensor``
        and ``shaft_velocity_motor`` (see :data:`epslog.quantities.BESIDE`).
    derivative : DerivativeSettings
        The differentiator behind ``T_d_ref``.
    """

    references: dict[str, Reference]
    missing: dict[str, str] = field(default_factory=dict)
    beside: dict[str, Reference] = field(default_factory=dict)
    derivative: DerivativeSettings | None = None

    @property
    def reconstruction(self) -> Reference | None:
        """``T_d_ref`` of eq. (1a) when the log has a ``driver_torque`` channel (else it is the reference)."""
        return self.beside.get("driver_torque_1a")


def driver_torque_1a(
    log: Log,
    params: Params,
    *,
    window_s: float = DEFAULT_DERIV_WINDOW,
    polyorder: int = DEFAULT_DERIV_ORDER,
    step: float | None = None,
    smoothed: Mapping[str, np.ndarray] | None = None,
) -> tuple[Reference, DerivativeSettings]:
    """``T_d_ref = J_s d(omega_s)/dt + d_s omega_s + y2`` from eq. (1a) [Nm].

    The derivative is :func:`savgol_derivative` of the wheel velocity;
    ``omega_s`` and ``y2`` pass through the same zero-phase Savitzky-Golay
    fit (:func:`savgol_smooth`), so that all three terms see one filter and
    the torque sensor's noise, which would otherwise go straight into
    ``T_d_ref``, is averaged too.

    Parameters
    ----------
    log : Log
        Needs ``wheel_velocity`` (y1 = omega_s) and ``torsion_bar_torque`` (y2).
    params : Params
        ``J_s`` and ``d_s`` are used.
    window_s : float
        Savitzky-Golay window [s].
    polyorder : int
        Savitzky-Golay polynomial degree.
    step : float, optional
        The median sample step [s] of the whole log, where ``log`` is one
        block of it (see :func:`window_samples`).
    smoothed : mapping of str to ndarray, optional
        ``wheel_velocity`` and ``torsion_bar_torque`` through this very
        filter already (:func:`epslog.references.residuals.prepare` of the
        same window), so that they are not filtered twice.

    Returns
    -------
    (Reference, DerivativeSettings)
    """
    log.require("wheel_velocity", "torsion_bar_torque")
    w, rate = window_samples(log.time, window_s, polyorder, step=step)
    y1 = log["wheel_velocity"]
    dy1 = savgol_derivative(log.time, y1, window=w, polyorder=polyorder, restarts=log.restarts)
    smoothed = smoothed or {}
    y1s = smoothed.get("wheel_velocity")
    if y1s is None:
        y1s = savgol_smooth(y1, window=w, polyorder=polyorder, restarts=log.restarts)
    y2s = smoothed.get("torsion_bar_torque")
    if y2s is None:
        y2s = savgol_smooth(log["torsion_bar_torque"], window=w, polyorder=polyorder, restarts=log.restarts)
    p = params.plant
    values = p.J_s * dy1 + p.d_s * y1s + y2s
    ref = Reference(
        quantity="driver_torque",
        values=values,
        unit="Nm",
        source=f"eq. (1a): J_s d(omega_s)/dt + d_s omega_s + y2 (zero-phase Savitzky-Golay, {w} samples, "
               f"order {polyorder})",
        channel="wheel_velocity",
    )
    return ref, DerivativeSettings(window_s=float(window_s), window=w, polyorder=int(polyorder), rate_hz=rate)


#: The channels that give each quantity a reference (its ground truth, or the testbed's sensor); the driver
#: torque always has one (eq. (1a) from the required channels).
REFERENCE_CHANNELS = {"rack_force": ("rack_force_true", "rack_force"),
                      "shaft_velocity": ("shaft_velocity", "motor_velocity")}  # fmt: skip


def has_reference(channels, quantity: str) -> bool:
    """Whether a log of ``channels`` (names) gives ``quantity`` a reference, as :func:`build_references` does."""
    needs = REFERENCE_CHANNELS.get(quantity)
    return needs is None or any(c in channels for c in needs)


def build_references(
    log: Log,
    params: Params,
    *,
    window_s: float = DEFAULT_DERIV_WINDOW,
    polyorder: int = DEFAULT_DERIV_ORDER,
    step: float | None = None,
    t_d_ref: tuple[Reference, DerivativeSettings] | None = None,
) -> References:
    """All references ``log`` provides, and why the others are missing.

    See the module docstring for where each comes from; ``step`` as for
    :func:`driver_torque_1a`; ``t_d_ref``, the :func:`driver_torque_1a` of
    the log's samples where the caller has it (of a block filtered with its
    context around it).
    """
    refs: dict[str, Reference] = {}
    missing: dict[str, str] = {}
    beside: dict[str, Reference] = {}
    if t_d_ref is None:
        t_d_ref = driver_torque_1a(log, params, window_s=window_s, polyorder=polyorder, step=step)
    recon, settings = t_d_ref
    r_m = params.plant.r_m
    # The testbed's own reference of each quantity (None where the log lacks its sensor) ...
    testbed = {
        "driver_torque": recon,
        "rack_force": Reference(quantity="rack_force", values=log["rack_force"], unit="N",
                                source="rack_force sensor", channel="rack_force") if "rack_force" in log else None,
        "shaft_velocity": Reference(quantity="shaft_velocity", values=log["motor_velocity"] / r_m, unit="rad/s",
                                    source=f"motor_velocity / r_m (r_m = {r_m:g})",
                                    channel="motor_velocity") if "motor_velocity" in log else None,
    }  # fmt: skip
    # ... and the channel that holds its ground truth, with how it is named in the output.
    # a driver_torque channel beside the simulator's other truth channels is the simulation's, else measured
    simulated = "rack_force_true" in log or "shaft_velocity" in log
    truth = {
        "driver_torque": ("driver_torque", "Nm",
                          f"driver_torque channel ({'ground truth' if simulated else 'measured'})"),
        "rack_force": ("rack_force_true", "N", "rack_force_true channel (ground truth)"),
        "shaft_velocity": ("shaft_velocity", "rad/s", "shaft_velocity channel (ground truth)"),
    }
    why = {"rack_force": "no rack_force channel (rack force sensor)",  # the channels of REFERENCE_CHANNELS
           "shaft_velocity": "no motor_velocity channel (nor shaft_velocity)"}  # fmt: skip
    beside_name = {quantity: name for name, quantity in BESIDE.items()}
    for q, (channel, unit, source) in truth.items():
        if channel in log:
            refs[q] = Reference(quantity=q, values=log[channel], unit=unit, source=source, channel=channel, truth=True)
            if testbed[q] is not None:
                beside[beside_name[q]] = testbed[q]
        elif testbed[q] is not None:
            refs[q] = testbed[q]
        else:
            missing[q] = why[q]
    return References(references=refs, missing=missing, beside=beside, derivative=settings)

