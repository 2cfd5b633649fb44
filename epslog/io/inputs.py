"""The files a command reads, each with what it is: those its outputs must never overwrite.

Every command that writes a file calls :func:`check_command_outputs` once,
before any work, with its outputs and what its settings name: the logs, the
parameter file, the reading options (the channel map and the DBC files its
``dbc`` list and ``--dbc`` name: the map is loaded to find them) and any
other file it reads (a sensors file, a baseline report, hold-out logs).  An
output that is one of these (by real path or by inode:
:func:`epslog.files.one_and_the_same`) is refused with exit code 4 and one line
naming the output and the input it is; an output into a missing or
read-only folder is refused as well (:func:`epslog.files.check_outputs`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ..files import check_outputs
from ..params import Params
from .mapping import mapping_inputs

# What a file a command reads is, in the words of the refusal (the map's and the DBC's: epslog.io.mapping).
LOG = "log"
PARAMETER_FILE = "parameter file"
SENSORS_FILE = "sensors file"
BASELINE = "baseline"
HOLDOUT_LOG = "hold-out log"


def command_inputs(*, logs: Iterable[str | Path] = (), params: Params | str | Path | None = None, read=None,
                   others: Iterable[tuple[str, str | Path | None]] = ()) -> list[tuple[str, Path]]:  # fmt: skip
    """The files a command reads, as ``(what, path)`` pairs.

    Parameters
    ----------
    logs : iterable of path
        The logs.
    params : Params or path, optional
        The parameter file (a :class:`~epslog.params.Params` read from a
        file: that file).
    read : ReadOptions, optional
        The reading options: the channel map and the DBC files
        (:func:`epslog.io.mapping.mapping_inputs`, which loads the map).
    others : iterable of (str, path or None)
        Any other file read, with what it is; ``None`` passes.

    Raises
    ------
    MappingError, UnitError
        The channel map does not load (as :func:`epslog.io.mapping.load_mapping`).
    """
    out = [(LOG, Path(p)) for p in logs]
    if isinstance(params, Params):
        if Path(params.source).is_file():  # else the preset, or parameters made in code
            out.append((PARAMETER_FILE, Path(params.source)))
    elif params is not None:
        out.append((PARAMETER_FILE, Path(params)))
    if read is not None:
        out += mapping_inputs(read.mapping, read.dbc)
    out += [(what, Path(p)) for what, p in others if p is not None]
    return out


def check_command_outputs(outputs: Iterable[str | Path | None], *, logs: Iterable[str | Path] = (),
                          params: Params | str | Path | None = None, read=None,
                          others: Iterable[tuple[str, str | Path | None]] = ()) -> None:  # fmt: skip
    """Refuse, before any work, an output that cannot be written or that is one of the command's inputs.

    The inputs are those :func:`command_inputs` gives for the same
    arguments; ``outputs`` as :func:`epslog.files.check_outputs` takes them
    (``None`` and ``-``, standard output, pass).

    Raises
    ------
    OutputError
        (exit code 4) As :func:`epslog.files.check_outputs`.
    MappingError, UnitError
        The channel map does not load.
    """
    check_outputs(list(outputs), command_inputs(logs=logs, params=params, read=read, others=others))


__all__ = ["BASELINE", "HOLDOUT_LOG", "LOG", "PARAMETER_FILE", "SENSORS_FILE", "check_command_outputs",
           "command_inputs"]  # fmt: skip
