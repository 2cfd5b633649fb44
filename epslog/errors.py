"""Exceptions raised by epslog, and the exit codes the command line maps them to.

Every error a user can cause derives from :class:`EpslogError`; its message is
one line that names what went wrong and where (file, channel, row, key).  The
command line prints it as ``Error: <message>`` and exits with the class's
``exit_code``:

====  ==========================================================
code  meaning
====  ==========================================================
0     success
1     a ``--fail-if`` gate did not hold (validate, batch)
2     usage error (bad option value, missing argument), from click
      or :class:`OptionError`
3     the input cannot be processed (file, format, channel, data,
      parameter file)
4     an output cannot be written (also a missing or read-only
      folder, found before any log is read)
130   interrupted by SIGINT (Ctrl-C): :class:`Interrupted`
143   interrupted by SIGTERM (``kill``, a CI runner, ``timeout``)
====  ==========================================================
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

EXIT_OK = 0
EXIT_GATE_FAILED = 1
EXIT_USAGE = 2
EXIT_INPUT = 3
EXIT_OUTPUT = 4
#: A process stopped by a signal exits 128 + the signal's number, as a shell reports one killed by it.
EXIT_SIGNAL_BASE = 128
#: Standard output closed by its reader (``| head``): the code of a process that SIGPIPE ended, as a shell
#: reports it, and not 1, which says a gate failed.
EXIT_PIPE_CLOSED = EXIT_SIGNAL_BASE + 13


class EpslogError(Exception):
    """Base class of every error epslog reports to its user."""

    exit_code = EXIT_INPUT


class InputFileError(EpslogError):
    """A log file is missing, unreadable, of unknown format, corrupt or empty."""


class ChannelError(EpslogError):
    """A required channel is missing from a log."""


class DataError(EpslogError):
    """A channel holds values that cannot be used (non-numeric, NaN, bad time base)."""


class ParameterError(EpslogError):
    """A parameter file or parameter value is invalid."""


class OutputError(EpslogError):
    """An output file cannot be written."""

    exit_code = EXIT_OUTPUT


class OptionError(EpslogError):
    """A malformed option value (``--segment``, ``--tolerance``, ``--fail-if``, a setting): a usage error."""

    exit_code = EXIT_USAGE


class MappingError(EpslogError):
    """A channel-mapping file (``--map``) is invalid: syntax, key, channel or unit."""


class UnitError(EpslogError):
    """A unit is unknown, or of the wrong dimension for the channel it is given for."""


def nearest_names(name: str, candidates: Iterable[str], *, n: int = 3) -> list[str]:
    """Return up to ``n`` names from ``candidates`` closest to ``name``.

    Used in error messages so that a misspelt channel or key points at the
    names that exist.  Case is ignored for the comparison.
    """
    candidates = list(candidates)
    lowered = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=n, cutoff=0.4)
    return [lowered[c] for c in close]


def a_or_an(word: str) -> str:
    """``word`` with its indefinite article, by its sound: ``an ASC``, ``a BLF``, ``an Attachment``, ``a Chunk``.

    An acronym (all capitals) is read letter by letter; another word by its first letter.
    """
    if word.isupper() and word.isalpha():
        vowel_sound = word[0] in "AEFHILMNORSX"
    else:
        vowel_sound = word[:1].lower() in "aeiou"
    return f"{'an' if vowel_sound else 'a'} {word}"


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """A ``"; did you mean 'a', 'b'?"`` suffix, or an empty string."""
    close = nearest_names(name, candidates)
    if not close:
        return ""
    return "; did you mean " + ", ".join(repr(c) for c in close) + "?"


class Interrupted(BaseException):
    """The command was stopped by SIGINT or SIGTERM (see :mod:`epslog.runtime.interrupts`).

    A :class:`BaseException`, as :class:`KeyboardInterrupt` is: the code that
    reports one bad log among many (``except Exception``) lets it through.

    Attributes
    ----------
    signum : int
        The signal.
    detail : str
        What was done or left undone when it came (``no report written``),
        or empty.
    """

    def __init__(self, signum: int, detail: str = "") -> None:
        super().__init__(signum)
        self.signum = int(signum)
        self.detail = detail

    @property
    def exit_code(self) -> int:
        """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
        return EXIT_SIGNAL_BASE + self.signum

    @property
    def message(self) -> str:
        """``interrupted (SIGINT)``, then ``; <detail>`` if any."""
        import signal

        try:
            name = signal.Signals(self.signum).name
        except ValueError:
            name = f"signal {self.signum}"
        return f"interrupted ({name})" + (f"; {self.detail}" if self.detail else "")

    def __str__(self) -> str:
        return self.message


class EpslogWarning(UserWarning):
    """Something the user should know about the input that did not stop the run.

    For example a truncated MCAP file read up to the damage, or timestamps
    sorted on request.  The command line prints each as one ``Warning: ...``
    line on stderr.
    """


class PlausibilityWarning(EpslogWarning):
    """A channel's values do not look like what its name and unit say: most likely a unit or a parameter mistake.

    The message says what looks wrong and what to put in the channel map
    (or the parameter file) to fix it.

    Attributes
    ----------
    channel : str
        The canonical channel that looks wrong.
    advice : str
        The line to write: a ``[channels]`` entry of the map, or a ``[plant]`` key.
    """

    def __init__(self, message: str, *, channel: str = "", advice: str = ""):
        super().__init__(message)
        self.channel = channel
        self.advice = advice


class TimeUnitWarning(PlausibilityWarning):
    """The time steps are far from an EPS log's 0.1 to 10 ms: a time in ms read as seconds, or the reverse."""


class WheelVelocityWarning(PlausibilityWarning):
    """``wheel_velocity`` is not the derivative of ``steering_angle``: deg/s read as rad/s, or the reverse."""


class MotorVelocityWarning(PlausibilityWarning):
    """``motor_velocity`` is not ``r_m`` times the shaft velocity of eq. (13): rpm read as rad/s, or a wrong ``r_m``."""


class InconsistentNoiseWarning(EpslogWarning):
    """The Kalman filter's innovations of a channel were larger than its noise model allows.

    The noise of that channel was raised to what the innovations showed and
    the filter run again; the message names the channel, by how much, and
    where to describe its sensor instead (``docs/kalman.md``).
    """
