"""What the command line prints, and where: results, notes, warnings, a progress line.

Standard output carries the results alone (tables, ``pass``/``FAIL`` lines,
a summary, JSON where asked for); everything else goes to standard error,
so that ``epslog batch ... > results.txt`` or ``| cat`` keeps only results.
How much is printed is the global ``-q``/``-v`` (a :class:`Console` on the
click context):

=========  ==================================================================
level      what is printed
=========  ==================================================================
``-qq``    results and errors only
``-q``     also warnings
(default)  also notes: what was written, gates that hold, what was skipped
``-v``     also details: how the log was read, how long each log took
=========  ==================================================================

A progress line is drawn on standard error only when it is a terminal (and
not under CI); every line printed while it shows first erases it and then
draws it again below, so that the bar and the lines never share a line.
Colour follows click: on a terminal only, never with ``NO_COLOR`` set or
``--no-color``, always with ``--color``.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import click

#: The levels of :meth:`Console.echo`, and the verbosity from which each is printed.
RESULT, WARNING, NOTE, DETAIL = -2, -1, 0, 1
#: The styles of what a line says (click.style keywords).
STYLES = {
    "pass": {"fg": "green"},
    "fail": {"fg": "red", "bold": True},
    "error": {"fg": "red", "bold": True},
    "warning": {"fg": "yellow"},
    "regression": {"fg": "red"},
}


def color_setting(flag: bool | None) -> bool | None:
    """Whether to colour (``ctx.color``): the flag if given, else off under ``NO_COLOR``, else click's (a terminal)."""
    if flag is not None:
        return flag
    if os.environ.get("NO_COLOR"):
        return False
    return None


@dataclass
class Progress:
    """A progress line on a terminal: ``label [#####-----] done/total``.

    Drawn with a carriage return and an erase-to-end-of-line, never a newline,
    so that :meth:`clear` leaves the line empty for the next line printed.
    """

    total: int
    label: str
    done: int = 0
    width: int = 30
    stream: object = field(default_factory=lambda: click.get_text_stream("stderr"))

    def draw(self) -> None:
        """Draw the line as it stands."""
        filled = self.width * self.done // self.total if self.total else self.width
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total}\x1b[K")
        self.stream.flush()

    def clear(self) -> None:
        """Erase the line (the cursor back at its start)."""
        self.stream.write("\r\x1b[K")
        self.stream.flush()

    def advance(self, steps: int = 1) -> None:
        """Count ``steps`` more done and redraw."""
        self.done = min(self.total, self.done + steps)
        self.draw()


@dataclass
class Console:
    """The verbosity of a run and its progress line, if one is showing.

    Attributes
    ----------
    verbosity : int
        ``-v`` count minus ``-q`` count: 0 by default.
    progress : Progress or None
        The progress line drawn on the terminal, while there is one.
    results_to_stderr : bool
        Whether results go to stderr too: standard output carries a report
        or JSON alone (``--report -``).
    """

    verbosity: int = 0
    progress: Progress | None = None
    results_to_stderr: bool = False

    def shows(self, level: int) -> bool:
        """Whether lines of ``level`` are printed."""
        return level == RESULT or self.verbosity >= level

    def echo(self, text: str, *, level: int = NOTE, err: bool | None = None, style: str | None = None,
             nl: bool = True) -> None:  # fmt: skip
        """Print ``text`` at ``level`` (results to stdout, the rest to stderr unless ``err`` says otherwise)."""
        if not self.shows(level):
            return
        if style is not None:
            text = click.style(text, **STYLES[style])
        if self.progress is not None:
            self.progress.clear()
        if err is None:
            err = level != RESULT or self.results_to_stderr
        click.echo(text, err=err, nl=nl)
        if self.progress is not None:
            self.progress.draw()

    def progress_wanted(self) -> bool:
        """Whether a progress line may be drawn: stderr is a terminal, not under CI, and notes are shown."""
        return self.shows(NOTE) and _is_terminal(sys.stderr) and not os.environ.get("CI")


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or closed
        return False


def console() -> Console:
    """The :class:`Console` of the running command (a default one outside a command)."""
    ctx = click.get_current_context(silent=True)
    found = ctx.find_object(Console) if ctx is not None else None
    return found if found is not None else Console()


__all__ = ["DETAIL", "NOTE", "RESULT", "STYLES", "WARNING", "Console", "Progress", "color_setting", "console"]
