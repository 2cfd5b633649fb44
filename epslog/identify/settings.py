"""How ``epslog identify`` fits the plant: :class:`IdentifySettings`, its release-test windows and fixed keys.

Standard library only: the command line parses ``--hands-off`` and ``--fix``
with these before it loads numpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..errors import OptionError, did_you_mean
from ..params import MAX_MAGNITUDE
from ..references.settings import (
    DEFAULT_DERIV_ORDER,
    DEFAULT_DERIV_WINDOW,
    DEFAULT_MAX_DELAY,
    HandsOff,
    parse_hands_off,
)
from ..runtime.limits import MAX_DERIV_WINDOW_S

__all__ = ["DEFAULT_MAX_CONDITION", "DEFAULT_MAX_REL_SE", "IDENTIFIABLE", "HandsOff", "IdentifySettings", "parse_fix",
           "parse_hands_off"]  # fmt: skip

#: Largest relative standard error of an identified parameter; above it the start value is kept.
DEFAULT_MAX_REL_SE = 0.05


#: Largest condition number of an equation's (column-scaled) regressors; above it the equation is refused.
DEFAULT_MAX_CONDITION = 1e6


#: The plant keys ``epslog identify`` fits, and so may hold with ``--fix``.
IDENTIFIABLE = ("k_s", "r_m", "J_t", "d_m", "r_t", "F_c", "J_s", "d_s")


def parse_fix(text: str) -> tuple[str, float]:
    """``KEY=VALUE`` of ``--fix`` into a pair; the key one of :data:`IDENTIFIABLE`.

    Raises
    ------
    OptionError
        Not ``KEY=VALUE``, an unknown key (with the nearest names), or a value
        that is not a finite number (``F_c`` may be 0, the others must be positive).
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep:
        raise OptionError(f"--fix '{text}': expected KEY=VALUE, e.g. r_m=18")
    if key not in IDENTIFIABLE:
        raise OptionError(f"--fix: unknown key '{key}'{did_you_mean(key, IDENTIFIABLE)} "
                          f"(identify fits {', '.join(IDENTIFIABLE)})")  # fmt: skip
    try:
        number = float(value)
    except ValueError:
        raise OptionError(f"--fix {key}: '{value}' is not a number") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and key != "F_c"):
        raise OptionError(f"--fix {key}: must be a positive finite number, got {value}")
    if number > MAX_MAGNITUDE:
        raise OptionError(f"--fix {key}: {value} is beyond {MAX_MAGNITUDE:g}, the largest value a parameter may take")
    return key, number


@dataclass(frozen=True, kw_only=True)
class IdentifySettings:
    """How ``epslog identify`` fits the plant.

    Attributes
    ----------
    hands_off : tuple of HandsOff
        Release-test windows, where eq. (1a) holds with ``T_d = 0``.
    fix : mapping of str to float
        Plant keys held at a known value (``--fix r_m=18``).
    deriv_window : float
        Savitzky-Golay window of every derivative and every smoothed regressor [s].
    deriv_order : int
        Its polynomial degree.
    friction : bool
        Fit the rack's Coulomb friction ``F_c`` in eq. (1b).
    max_rel_se : float
        Largest relative standard error of an identified value; above it the
        start value is kept, with a warning.
    max_condition : float
        Largest condition number of an equation's scaled regressors; above
        it the equation is not fitted (its parameters cannot be separated).
    write_bounds : bool
        Write the observer bounds ``L1``, ``L2`` measured on the logs into
        ``[observer]`` (``--bounds``); by default they are comments beside
        the start's: they describe the manoeuvres, not the testbed.
    max_delay : float
        Widest delay of an input searched either way [s].
    instruments : bool
        Fit eq. (13) by instrumental variables, its regressors lagged past
        the filter window as instruments, which takes out the bias that the
        velocities' sensor noise gives least squares, at a larger variance;
        ``False`` (``--least-squares``): least squares, as the other
        equations (``docs/identification.md``).
    """

    hands_off: tuple[HandsOff, ...] = ()
    fix: Mapping[str, float] = field(default_factory=dict)
    deriv_window: float = DEFAULT_DERIV_WINDOW
    deriv_order: int = DEFAULT_DERIV_ORDER
    friction: bool = True
    max_rel_se: float = DEFAULT_MAX_REL_SE
    max_condition: float = DEFAULT_MAX_CONDITION
    write_bounds: bool = False
    max_delay: float = DEFAULT_MAX_DELAY
    instruments: bool = True

    def __post_init__(self) -> None:
        for key in self.fix:
            if key not in IDENTIFIABLE:
                raise OptionError(f"--fix: unknown key '{key}'{did_you_mean(key, IDENTIFIABLE)}")
        if not (0 < self.deriv_window <= MAX_DERIV_WINDOW_S):
            raise OptionError(f"the derivative window must be a positive number of seconds up to "
                              f"{MAX_DERIV_WINDOW_S:g}, got {self.deriv_window}")  # fmt: skip
        if self.deriv_order < 1:
            raise OptionError(f"the derivative's polynomial degree must be at least 1, got {self.deriv_order}")
        if not (self.max_delay > 0 and math.isfinite(self.max_delay)):
            raise OptionError(f"the widest delay searched must be a positive number of seconds, got {self.max_delay}")
        if not self.max_rel_se > 0:
            raise OptionError(f"the largest relative standard error must be positive, got {self.max_rel_se}")
