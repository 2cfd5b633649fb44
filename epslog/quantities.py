"""The quantities epslog estimates and validates, declared once.

Three are estimated (``driver_torque``, ``shaft_velocity``, ``rack_force``);
each is validated against its reference (ground truth where the log has it,
else the testbed's own reference, see :mod:`epslog.references`).  Where the
reference is ground truth, the same estimate is also validated against the
testbed's reference under a name of its own (``driver_torque_1a``,
``rack_force_sensor``, ``shaft_velocity_motor``): the figures a testbed
without the truth would see.  Validation, gates, reports and recordings all
read this table.  Standard library only: the command line reads it while it
parses its options.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Quantity:
    """One validated quantity.

    Attributes
    ----------
    name : str
        How metrics, gates and reports name it.
    unit : str
        Its SI unit.
    estimate : str
        The estimated quantity it compares (itself, or the one it is
        reported beside).
    label : str
        Short label for report tables.
    """

    name: str
    unit: str
    estimate: str
    label: str

    @property
    def beside(self) -> bool:
        """Whether it is a testbed reference reported beside ground truth."""
        return self.name != self.estimate


#: Every validated quantity, in output order.
QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity(name="rack_force", unit="N", estimate="rack_force", label="F"),
        Quantity(name="driver_torque", unit="Nm", estimate="driver_torque", label="T_d"),
        Quantity(name="shaft_velocity", unit="rad/s", estimate="shaft_velocity", label="omega_t"),
        Quantity(name="driver_torque_1a", unit="Nm", estimate="driver_torque", label="T_d vs (1a)"),
        Quantity(name="rack_force_sensor", unit="N", estimate="rack_force", label="F vs sensor"),
        Quantity(name="shaft_velocity_motor", unit="rad/s", estimate="shaft_velocity", label="omega_t vs motor"),
    )
}
#: The estimated quantities, in output order.
ESTIMATED = tuple(q.name for q in QUANTITIES.values() if not q.beside)
#: The testbed reference reported beside a ground-truth reference: name -> the estimated quantity.
BESIDE = {q.name: q.estimate for q in QUANTITIES.values() if q.beside}
#: SI unit of each quantity.
UNITS = {q.name: q.unit for q in QUANTITIES.values()}
