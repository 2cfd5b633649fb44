"""Whether a log's values look like what the plant makes of them: the plausibility checks that need the plant.

The motor turns ``r_m`` times as fast as the intermediate shaft, and eq. (13)
gives the shaft's velocity from the log alone: ``omega_t = omega_s -
(dy2/dt) / k_s``.  :func:`check_motor_velocity` fits the motor velocity's
integral over short windows to ``r_m`` times the shaft's (the wheel
velocity's integral less the torsion bar torque's change over ``k_s``) and
warns (:class:`~epslog.errors.MotorVelocityWarning`) where they disagree:
9.55 times is rpm read as rad/s, 57.3 times deg/s, ``1 / r_m`` a velocity
logged at the shaft, a minus sign a sign, anything else beyond
:data:`R_M_TOLERANCE` a wrong ``r_m`` in the parameters.  It runs where a
command knows the plant (``estimate``, ``validate``), on the same sample
of the log as the checks of :mod:`epslog.io.plausible`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from ..errors import MotorVelocityWarning, PlausibilityWarning
from ..io.plausible import (
    MIN_CORRELATION,
    UNIT_TOLERANCE,
    compared,
    log_warnings,
    map_entry,
    put,
    window_changes,
    window_integrals,
)
from ..log import Log
from ..params import Params
from ..units import UNITS as UNIT_TABLE
from ..units import unit_of_size

#: A motor velocity within this share of ``r_m`` times the shaft's is right.
R_M_TOLERANCE = 0.1
#: The channels the check needs.
CHANNELS = ("wheel_velocity", "torsion_bar_torque", "motor_velocity")


def check_plant(log: Log, params: Params, sample: Sequence[Log] | None = None) -> list[PlausibilityWarning]:
    """The plausibility warnings that need the plant (not issued: see :func:`epslog.io.plausible.issue`).

    ``sample``: pieces of consecutive samples of ``log`` to check on
    (:func:`~epslog.align.facts.sample_of` of it by default); a log whose
    time or wheel velocity looks wrong is not checked (the shaft velocity
    integrates the one over the other).
    """
    from ..align.facts import sample_of

    return plant_warnings(sample_of(log) if sample is None else sample, params, log.metadata, source=log.source)


def plant_warnings(sample: Sequence[Log], params: Params, metadata: Mapping, *,
                   source: str = "") -> list[PlausibilityWarning]:  # fmt: skip
    """The warnings of :func:`check_plant` from a sample of the log, its metadata and its name.

    None where the log alone looks wrong (:func:`epslog.io.plausible.log_warnings`): the shaft velocity of
    eq. (13) integrates the wheel velocity over the log's time.
    """
    if log_warnings(sample, metadata):
        return []
    found = check_motor_velocity(sample, params, metadata, source=source)
    return [found] if found is not None else []


def check_motor_velocity(sample: Sequence[Log], params: Params, metadata: Mapping, *,
                         source: str = "") -> MotorVelocityWarning | None:  # fmt: skip
    """``motor_velocity`` against ``r_m`` times the shaft velocity of eq. (13), where the log has its channels."""
    if not sample or not all(c in sample[0] for c in CHANNELS):
        return None
    k_s, r_m = params.plant.k_s, params.plant.r_m

    def shaft(p: Log, h: int):
        return window_integrals(p, "wheel_velocity", h) - window_changes(p, "torsion_bar_torque", h) / k_s

    g, r, _ = compared(sample, lambda p, h: window_integrals(p, "motor_velocity", h), shaft)
    if not (abs(r) >= MIN_CORRELATION and math.isfinite(g)) or abs(g / r_m - 1.0) <= R_M_TOLERANCE:
        return None
    info = (metadata.get("channels") or {}).get("motor_velocity") or {}
    read = UNIT_TABLE.get(info.get("unit") or "rad/s")
    label = info.get("source") or ""
    head = (f"{source}: " if source else "") + (
        f"motor_velocity ({label + ', ' if label else ''}read in {read.name}) is {g:.4g} times the shaft velocity "
        f"of eq. (13), where r_m = {r_m:g}")  # fmt: skip
    scale = float(info.get("scale", 1.0))
    sign = -1.0 if g < 0 else 1.0
    for at_shaft in (1.0, r_m):  # a motor velocity, or one logged at the shaft (then scale = r_m)
        fix = unit_of_size("angular velocity", read.scale * r_m / (abs(g) * at_shaft), tolerance=UNIT_TOLERANCE)
        if fix is None or (fix is read and at_shaft == 1.0 and sign > 0):
            continue
        entry = map_entry("motor_velocity", info, unit=fix.name, scale=scale * sign * at_shaft)
        what = [f"in {fix.name}, not {read.name}"] if fix is not read else []
        what += ["logged at the shaft, not at the motor"] if at_shaft != 1.0 else []
        what += ["of the opposite sign"] if sign < 0 else []
        return MotorVelocityWarning(f"{head}: it looks to be {' and '.join(what)}; "
                                    f"{put(entry, metadata, 'motor_velocity')}",
                                    channel="motor_velocity", advice=entry)  # fmt: skip
    advice = f"r_m = {g:.4g}"
    return MotorVelocityWarning(
        f"{head}: no unit explains it; if the gear ratio is {g:.4g}, put {advice} in the [plant] of the parameter file "
        "(epslog identify fits it from the log)", channel="motor_velocity", advice=advice)  # fmt: skip
