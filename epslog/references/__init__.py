"""Reference signals to validate the observers against: the references step of the pipeline.

:mod:`.build` builds what a log provides (ground truth, or the testbed's
own references: eq. (1a), the rack force sensor, the motor velocity);
:mod:`.savgol` is the zero-phase differentiator behind them; :mod:`.residuals`
checks whether a parameter set fits a log at all (eqs. (13) and (1b));
:mod:`.bounds` measures the observer bounds (11) and (16); :mod:`.sensors`
measures and undoes the sensors' offsets and finds their delays;
:mod:`.settings` holds the differentiators' and the sensors' settings.  The names below are imported on
first use, so that the settings load no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    **{name: "build" for name in ("DerivativeSettings", "REFERENCE_CHANNELS", "Reference", "References",
                                  "build_references", "driver_torque_1a", "has_reference")},
    **{name: "savgol" for name in ("savgol_derivative", "savgol_filter", "savgol_smooth", "window_samples")},
    **{name: "residuals" for name in ("EquationResidual", "equation_residuals")},
    **{name: "bounds" for name in ("BoundsEstimate", "estimate_bounds")},
    **{name: "settings" for name in ("BoundsSettings", "DEFAULT_DERIV_ORDER", "DEFAULT_DERIV_WINDOW",
                                     "DEFAULT_MAX_DELAY", "HandsOff", "SensorSettings", "parse_hands_off")},
    **{name: "sensors" for name in ("ChannelCorrection", "DelayEstimate", "SensorCorrections", "correct_log",
                                    "estimate_delays", "sensor_corrections")},
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
