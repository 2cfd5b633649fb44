"""The identify stage: a testbed's own plant from its own logs (``epslog identify``).

:mod:`.settings` (the release-test windows, fixed keys and limits),
:mod:`.plant` (least squares on eqs. (13), (1b) and (1a), and the parameter
file it writes).  The filter it fits the equations through is
:func:`epslog.references.residuals.prepare`, which ``validate`` uses for the
residuals of the same equations.  The names below are imported on first use.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    **{name: "settings" for name in ("HandsOff", "IDENTIFIABLE", "IdentifySettings", "parse_fix",
                                     "parse_hands_off")},
    **{name: "plant" for name in ("EquationFit", "IdentifyResult", "ParameterEstimate", "identify",
                                  "identify_files")},
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
