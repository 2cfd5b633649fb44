"""What every estimator returns: :class:`Estimates`, one value per input sample, and the rack friction's removal."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from ..log import check_finite
from ..params import Params
from ..quantities import ESTIMATED

#: What a NaN or infinite estimate says, and where to look.
DIVERGED = "the estimator diverged: check the parameter file's plant and gains, and the map's offsets and units"


@dataclass(eq=False, kw_only=True)
class Estimates:
    """Estimator outputs, one value per input sample.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s] (those of the log).
    driver_torque : ndarray, shape (n,)
        ``T_d_hat`` [Nm], observer A.
    shaft_velocity : ndarray, shape (n,)
        ``x2_hat = omega_t_hat`` [rad/s], observer B.
    rack_force : ndarray, shape (n,)
        ``F_hat`` [N], observer C.
    kappa5 : ndarray, shape (n,)
        The adaptive gain ``k5`` of observer C; all NaN for the methods
        without one (the column is kept so that every method writes the
        same table).
    method : str
        The method used (a key of :data:`epslog.observers.methods.METHODS`).
    diagnostics : mapping of str to object
        What the method says of its run, by name: the paper's observers
        their ``gains`` (:class:`~epslog.observers.gains.Gains`), the Kalman
        methods their ``noise`` levels
        (:class:`~epslog.observers.kalman.KalmanNoise`, and which of them
        were derived from the log).
    """

    time: np.ndarray
    driver_torque: np.ndarray
    shaft_velocity: np.ndarray
    rack_force: np.ndarray
    kappa5: np.ndarray
    method: str
    diagnostics: Mapping[str, object] = field(default_factory=dict)

    #: Column names of the estimate output table, in order.
    COLUMNS = ("time", "driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5")
    #: SI unit of each output column (kappa5: the adaptive gain k5 of (23a), the unit of delta).
    UNITS = {"time": "s", "driver_torque_est": "Nm", "shaft_velocity_est": "rad/s", "rack_force_est": "N",
             "kappa5": "rad^(1/2)/s^(3/2)"}  # fmt: skip
    #: What each output column is, in a few words (MF4 channel comments, MCAP schema descriptions).
    COMMENTS = {"time": "sample time of the log", "driver_torque_est": "estimated driver torque T_d",
                "shaft_velocity_est": "estimated intermediate-shaft velocity omega_t",
                "rack_force_est": "estimated rack force F (the rack friction F_c taken out where the parameters "
                                  "give it)",
                "kappa5": "adaptive gain k5 of the rack-force observer (NaN for a method without one)"}  # fmt: skip

    def columns(self) -> dict[str, np.ndarray]:
        """The output table: ``time`` and the estimates under their output names."""
        return {
            "time": self.time,
            "driver_torque_est": self.driver_torque,
            "shaft_velocity_est": self.shaft_velocity,
            "rack_force_est": self.rack_force,
            "kappa5": self.kappa5,
        }

    def to_pandas(self):
        """The output table as a ``pandas.DataFrame`` indexed by ``time`` [s], a column per estimate.

        The columns are those of :meth:`columns` (the table ``estimate -o``
        writes); their units are in ``DataFrame.attrs["units"]``.
        """
        import pandas as pd

        cols = self.columns()
        frame = pd.DataFrame({k: v for k, v in cols.items() if k != "time"}, index=pd.Index(cols["time"], name="time"))
        frame.attrs["units"] = dict(self.UNITS)
        frame.attrs["method"] = self.method
        return frame

    def check_finite(self, *, source: str, offset: int = 0) -> None:
        """Raise :class:`~epslog.errors.DataError` naming the first NaN or infinite estimate (a diverged run).

        ``offset``: the log's row of the first sample (0-based), for estimates of a block.
        """
        for q in ESTIMATED:
            check_finite(getattr(self, q), source=source, channel=q, what="estimate", offset=offset, hint=DIVERGED)

    def slice(self, a: int, b: int) -> Estimates:
        """The estimates of samples ``a:b`` (views)."""
        return Estimates(time=self.time[a:b], driver_torque=self.driver_torque[a:b],
                         shaft_velocity=self.shaft_velocity[a:b], rack_force=self.rack_force[a:b],
                         kappa5=self.kappa5[a:b], method=self.method, diagnostics=self.diagnostics)  # fmt: skip


def without_friction(est: Estimates, params: Params) -> Estimates:
    """The estimates with the rack's Coulomb friction taken out of the rack force.

    The estimators' model has no friction: the unknown input they estimate
    is the whole force at the pinion, friction included.  A rack force
    sensor on a tie rod measures the force without it, so with a friction
    ``F_c`` in the parameters the estimate becomes
    ``F - F_c tanh(omega_t / FRICTION_VELOCITY)`` with the estimated shaft
    velocity (:func:`epslog.model.rack_friction`), sample by sample, as an
    ECU could.  Without friction the estimates are returned as they are.
    """
    F_c = params.plant.F_c
    if not F_c > 0:
        return est
    from ..model import rack_friction

    return replace(est, rack_force=est.rack_force - rack_friction(est.shaft_velocity, F_c=F_c))
