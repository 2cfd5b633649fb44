"""The identify stage: a testbed's own plant from its own logs (``epslog identify``).

:mod:`.settings` (the release-test windows, fixed keys and limits),
:mod:`.regression` (one equation over several logs: least squares, or
instrumental variables, with their standard errors), :mod:`.plant` (the
rows of eqs. (13), (1b) and (1a), the inputs' delays, the sensors, and the
parameter file it writes).  The filter it fits the equations through is
:func:`epslog.references.residuals.prepare`, which ``validate`` uses for the
residuals of the same equations.  The names below are imported on first use.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    **{name: "settings" for name in ("HandsOff", "IDENTIFIABLE", "IdentifySettings", "parse_fix",
                                     "parse_hands_off")},
    "EquationFit": "regression",
    **{name: "plant" for name in ("IdentifyResult", "ParameterEstimate", "identify",
                                  "identify_files")},
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
