"""The settings of the references' differentiators: their defaults, and how the bounds are measured.

Standard library only: the settings of ``validate`` and ``identify`` read
these defaults, and ``tune --bounds`` makes a :class:`BoundsSettings`, while
the command line builds its options, before numpy is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import OptionError

#: Default length of the Savitzky-Golay window behind T_d_ref [s] (41 samples at 1 kHz).
DEFAULT_DERIV_WINDOW = 0.04


#: Default degree of its polynomial.
DEFAULT_DERIV_ORDER = 3


@dataclass(frozen=True, kw_only=True)
class BoundsSettings:
    """How ``tune --bounds`` measures the bounds L1 and L2 (:func:`epslog.references.bounds.estimate_bounds`).

    Attributes
    ----------
    margin : float
        The bound used is the measured one times this (at least 1).
    percentile : float
        Percentile of the absolute derivative taken as the measured bound, in (0, 100].
    window : float
        Window of the Savitzky-Golay differentiator [s].
    """

    margin: float = 1.5
    percentile: float = 99.9
    window: float = 0.02

    def __post_init__(self) -> None:
        if not self.margin >= 1.0:
            raise OptionError(f"the margin must be at least 1, got {self.margin}")
        if not 0 < self.percentile <= 100:
            raise OptionError(f"the percentile must be in (0, 100], got {self.percentile}")
        if not self.window > 0:
            raise OptionError(f"the derivative window must be positive, got {self.window}")
