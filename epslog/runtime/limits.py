"""The ranges option values must lie in: physical sense for an EPS testbed, and what one machine can run.

Each settings object checks its values against these before any work (an
:class:`~epslog.errors.OptionError`, exit code 2, that states the range),
and the command line shows them in its help; what depends on the log (a
window longer than the log, a grid that would not fit in memory) is
checked once the log's length is known.  Standard library only: the command
line reads them at start-up.
"""

from numbers import Real

#: Rates of a resampling grid or an export raster [Hz]: no EPS signal is
#: sampled slower than a CAN message's 1 Hz or faster than a DAQ's 1 MHz.
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 1e6
#: The shortest simulation [s]: a few steps of the simulator's 1 kHz raster.
MIN_SIM_DURATION_S = 0.01
#: Multiples of the sensors' noise a simulation may take: beyond, the noise alone exceeds every signal's range.
MAX_NOISE_SCALE = 1e3
#: The longest window of the Savitzky-Golay derivative filter [s]: the steering dynamics lie above 0.1 Hz.
MAX_DERIV_WINDOW_S = 10.0
#: Highest polynomial degree of the Savitzky-Golay derivative filter: beyond, the filter only follows the noise.
MAX_DERIV_ORDER = 12
#: Worker processes of one run: more than any machine's cores, each holding a log.
MAX_JOBS = 256
#: The time limit of one log in a batch [s]: at least a second, at most about a fortnight (0: none).
MIN_LOG_TIMEOUT_S = 1.0
MAX_LOG_TIMEOUT_S = 1e6
#: Candidates of one round of a tune search.
MAX_POPULATION = 1024
#: The smallest held-out share of each log in a tune search but 0: one 2 s block in 100.
MIN_HOLDOUT = 0.01
#: The widest margin over a measured bound in tune --bounds: beyond, the gains are no longer bounds.
MAX_MARGIN = 100.0
#: The most samples a recording holds one by one.
MAX_RRD_SAMPLES = 100_000_000


def rate_problem(rate: float, what: str = "the rate") -> str | None:
    """Why ``rate`` [Hz] is out of range (a message), or ``None``."""
    if not (isinstance(rate, Real) and not isinstance(rate, bool) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ):
        return f"{what} must be between {MIN_RATE_HZ:g} Hz and {MAX_RATE_HZ:g} Hz, got {rate}"
    return None


__all__ = [
    "MAX_DERIV_ORDER", "MAX_DERIV_WINDOW_S", "MAX_JOBS", "MAX_LOG_TIMEOUT_S", "MAX_MARGIN", "MAX_NOISE_SCALE",
    "MAX_POPULATION", "MAX_RATE_HZ", "MAX_RRD_SAMPLES", "MIN_HOLDOUT", "MIN_LOG_TIMEOUT_S", "MIN_RATE_HZ",
    "MIN_SIM_DURATION_S", "rate_problem",
]  # fmt: skip
