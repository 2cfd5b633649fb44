"""``epslog estimate``: a log read, the estimator run, the estimates written (:func:`estimate_file`).

The estimates are written one block at a time where the estimator runs
block by block, so that memory holds the log and one block, in the format
the output's suffix picks (:mod:`epslog.outputs.formats`); a Rerun
recording is sent part by part as each exists.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import OptionError
from ..io.inputs import check_command_outputs
from ..log import OPTIONAL, REQUIRED, Log
from ..observers.estimates import Estimates
from ..observers.methods import DEFAULT_METHOD, get_method
from ..params import Params, load_params

if TYPE_CHECKING:
    import numpy as np

    from ..io import ReadOptions
    from ..outputs.formats import OutputColumn, OutputFormat
    from ..references.sensors import SensorCorrections
    from ..references.settings import SensorSettings


@dataclass(eq=False, kw_only=True)
class EstimateResult:
    """What :func:`estimate_file` did.

    Attributes
    ----------
    log : Log
        The log that was read.
    estimates : Estimates or None
        The observer outputs; ``None`` when they were written block by block
        and not kept (``keep_estimates=False``).
    params : Params
        The parameters used.
    output : Path or None
        The file written (``-``: standard output), if any.
    corrections : SensorCorrections or None
        The offsets subtracted from the inputs and the delays applied when
        the log was read (:mod:`epslog.references.sensors`).
    clocks : str or None
        How the method took inputs that came on clocks of their own, in one
        line (:func:`epslog.observers.clocks.clock_note`); ``None`` for a
        log on one clock.
    """

    log: Log
    estimates: Estimates | None
    params: Params
    output: Path | None
    corrections: SensorCorrections | None = None
    clocks: str | None = None


def estimate_file(
    log_path: str | Path,
    *,
    output: str | Path | None = None,
    params: Params | str | Path | None = None,
    method: str = DEFAULT_METHOD,
    rrd: str | Path | None = None,
    read: ReadOptions | None = None,
    keep_estimates: bool = True,
    rrd_max_samples: int | None = None,
    sensors: SensorSettings | None = None,
    with_inputs: bool = False,
) -> EstimateResult:
    """Read a log, run the observers, and write the estimates.

    Parameters
    ----------
    log_path : str or Path
        The log, in any format :func:`epslog.io.read_log` reads.
    output : str or Path, optional
        Where to write the estimates, by suffix (``.parquet``, ``.csv``,
        ``.mf4``, ``.mcap``: :data:`epslog.outputs.formats.OUTPUT_FORMATS`;
        ``-``: CSV to standard output): ``time`` [s] (the log's, as read),
        ``driver_torque_est`` [Nm], ``shaft_velocity_est`` [rad/s],
        ``rack_force_est`` [N], ``kappa5`` (in MCAP only for a method with it).
    params : Params or path, optional
        A parameter set, or a parameter file over the built-in preset.
    method : str
        The estimator (see :data:`epslog.observers.methods.METHODS`).
    rrd : str or Path, optional
        Also write a Rerun recording of the run (see :mod:`epslog.outputs.rrd`).
    read : ReadOptions, optional
        How to read a log that is not canonical: channel map, resampling,
        time source, sorting, filling (see :class:`epslog.io.ReadOptions`).
    keep_estimates : bool
        Keep the estimates in the result.  With ``False``, an ``output`` and
        no ``rrd``, they are computed and written a block at a time, only
        the current block held beside the log (the result's ``estimates`` is
        then ``None``): the CLI's way.  The output is the same, value for value.
    rrd_max_samples : int, optional
        Longest log recorded sample by sample, else a min/max-per-bucket overview (:mod:`epslog.outputs.rrd`).
    sensors : SensorSettings, optional
        The log's hands-off windows, where the torque sensor's offset is
        measured (it wins over the parameter file's); the parameter file's
        ``[sensors.<channel>]`` offsets and delays are applied either way.
    with_inputs : bool
        Also write the log's canonical channels beside the estimates, on its
        time base: the inputs as the estimator took them (the parameter
        file's offsets and delays applied), the references the log has.

    Raises
    ------
    OptionError
        An unknown output format; ``with_inputs`` without an ``output``.
    """
    from ..observers.run import preload

    get_method(method)
    loading = preload(method)  # the compiled kernel loads while the log is read
    if rrd is not None:
        from ..outputs.rrd import panels_for
        from ..outputs.rrd import preload as preload_rerun

        preload_rerun(panels_for(method), ("/info/run", "/info/parameters"))  # and rerun, for the recording
    fmt = _check_estimate_outputs(output, rrd, log_path=log_path, params=params, read=read)
    if with_inputs and output is None:
        raise OptionError("--with-inputs copies the log's channels beside the estimates: give -o/--output")
    params = params if isinstance(params, Params) else load_params(params)
    log, corrections = _read_corrected(log_path, read, params, sensors, _channels(rrd, with_inputs))
    loading.join()
    meta = {"epslog.method": method, "epslog.log": str(log_path), "epslog.params": params.to_toml()}
    out = None if fmt is None else _Output(output, fmt, output_columns(log, method, fmt, with_inputs=with_inputs),
                                           meta, log, log_path)  # fmt: skip

    est, written = _run(out, rrd, log=log, params=params, method=method, log_path=log_path,
                        keep_estimates=keep_estimates, max_samples=rrd_max_samples)  # fmt: skip
    return EstimateResult(log=log, estimates=est, params=params, output=written, corrections=corrections,
                          clocks=_clocks(log, method))


def _channels(rrd, with_inputs: bool) -> tuple[str, ...]:
    """The channels to read: the estimate needs the required ones only, the recording shows the references too,
    and ``--with-inputs`` copies every canonical channel the log has."""
    if with_inputs:
        return (*REQUIRED, *OPTIONAL)
    shown = ("rack_force", "motor_velocity", "driver_torque", "shaft_velocity", "rack_force_true")
    return REQUIRED if rrd is None else (*REQUIRED, *shown)


def _run(out: _Output | None, rrd, *, log: Log, params: Params, method: str, log_path, keep_estimates: bool,
         max_samples: int | None) -> tuple[Estimates | None, Path | None]:
    """Estimate ``log`` and write ``out`` and the recording ``rrd`` (each if asked for): the estimates (``None``
    where streamed block by block) and the file written."""
    from ..observers.run import estimate

    if rrd is None and out is not None and not keep_estimates:
        return None, _stream_output(out, log, params, method=method, log_path=log_path)
    if rrd is None:
        est = estimate(log, params, method=method)
        est.check_finite(source=str(log_path))
        return est, None if out is None else out.write_whole(est)
    to_file = out if out is not None and not out.to_stdout else None
    est, written = _estimate_with_rrd(rrd, log=log, params=params, method=method, log_path=log_path,
                                      output=to_file, max_samples=max_samples)  # fmt: skip
    if out is not None and out.to_stdout:  # once the recording is in place: standard output is no file to undo
        written = out.write_whole(est)
    return est, written


def output_columns(log: Log, method: str, fmt: OutputFormat, *, with_inputs: bool = False) -> list[OutputColumn]:
    """The columns ``estimate -o`` writes of ``log``: ``time``, the estimates, and with ``with_inputs`` the log's
    canonical channels; ``kappa5`` left out of a format without NaN (MCAP's JSON) for a method without the gain."""
    from ..log import DESCRIPTIONS, UNITS
    from ..outputs.formats import OutputColumn

    names = [n for n in Estimates.COLUMNS if fmt.holds_nan or n != "kappa5" or get_method(method).has_adaptive_gain]
    cols = [OutputColumn(name=n, unit=Estimates.UNITS[n], comment=Estimates.COMMENTS[n],
                         group="" if n == "time" else "estimates") for n in names]  # fmt: skip
    if with_inputs:
        cols += [OutputColumn(name=n, unit=UNITS[n], comment=f"{DESCRIPTIONS[n]}, as the estimator took it"
                              if n in REQUIRED else DESCRIPTIONS[n], group="log")
                 for n in (*REQUIRED, *OPTIONAL) if n in log]  # fmt: skip
    return cols


class _Output:
    """The output asked for: where, its format, its columns, and the rows of a run to write there."""

    def __init__(self, path, fmt: OutputFormat, columns: list[OutputColumn], meta: dict, log: Log, log_path):
        from ..outputs.formats import STDOUT, time_origin_ns

        self.path, self.fmt, self.columns, self.meta, self.log = path, fmt, columns, meta, log
        self.inputs = [log_path]
        self.to_stdout = str(path) == STDOUT
        self.origin_ns = time_origin_ns(log.metadata.get("reader") or {})

    def open(self, into=None):
        """The format's writer of the output (a context manager)."""
        return self.fmt.open(self.path, self.columns, metadata=self.meta, origin_ns=self.origin_ns,
                             inputs=self.inputs, into=into)  # fmt: skip

    def rows(self, est: Estimates, start: int) -> dict[str, np.ndarray]:
        """The rows of ``est`` (the estimates of the log's samples ``start:``) under every column's name."""
        made = est.columns()
        stop = start + est.time.size
        return {c.name: made[c.name] if c.name in made else self.log[c.name][start:stop] for c in self.columns}

    def write_whole(self, est: Estimates, into=None) -> Path:
        """Write the estimates of the whole log ``est`` (``into``: a temporary file the caller renames)."""
        with self.open(into) as writer:
            writer.write(self.rows(est, 0))
        return Path(self.path)


def _stream_output(out: _Output, log: Log, params: Params, *, method: str, log_path) -> Path:
    """Estimate ``log`` a block at a time, each written as it is made; a block that diverged writes nothing."""
    from ..observers.run import iter_estimate
    from ..outputs.tables import ROW_GROUP_ROWS

    with out.open() as writer:
        row = 0
        for block in iter_estimate(log, params, method=method, block=ROW_GROUP_ROWS):
            block.check_finite(source=str(log_path), offset=row)
            writer.write(out.rows(block, row))
            row += block.time.size
    return Path(out.path)


def _read_corrected(log_path, read, params: Params, sensors, channels):
    """The log read with the parameter file's delays, its inputs' offsets subtracted, and what was done; the
    plausibility warnings of the plant given (:func:`_check_plant`)."""
    from ..io import read_log
    from ..io.options import with_sensor_delays
    from ..references.sensors import check_windows, correct_log
    from ..references.settings import SensorSettings

    sensors = sensors if sensors is not None else SensorSettings()
    check_windows(sensors, [str(log_path)])
    log = read_log(log_path, with_sensor_delays(read, params), channels=channels)
    _check_plant(log, params)
    return correct_log(log, params, sensors, name=str(log_path))


def _check_plant(log: Log, params: Params) -> None:
    """The plausibility warnings of the plant (:mod:`epslog.references.plausible`): of the motor velocity, where
    the recording reads it (the estimate needs it not)."""
    from ..io.plausible import issue
    from ..references.plausible import check_plant

    issue(check_plant(log, params), log)


def _clocks(log: Log, method: str) -> str | None:
    """How ``method`` took inputs that came on clocks of their own, in one line (or ``None``): those ``log``
    recorded, or, for a method that takes each sample at its own instant, those the file resampled (as well)."""
    from ..observers.clocks import clock_note

    own_clocks = get_method(method).own_clocks
    if not own_clocks:
        return clock_note(log.time, log.recorded, method=method, own_clocks=own_clocks)
    from ..observers.kalman_events import input_samples

    samples, how = input_samples(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                                 log.recorded, restarts=log.restarts)  # fmt: skip
    return clock_note(log.time, samples, method=method, own_clocks=True, resampled=how == "resampled")


def _check_estimate_outputs(output, rrd, *, log_path, params, read) -> OutputFormat | None:
    """The format of ``output`` (``None`` without one); refused, before the log is read, an output of an unknown
    kind, in a missing or read-only folder, or over one of the command's inputs (the log, the parameter file,
    the map and its DBC files)."""
    from ..outputs.formats import output_format

    fmt = None if output is None else output_format(output)
    if rrd is not None and Path(rrd).suffix.lower() != ".rrd":
        raise OptionError(f"{rrd}: a Rerun recording must end in .rrd")
    check_command_outputs((output, rrd), logs=[log_path], params=params, read=read)
    return fmt


def _estimate_with_rrd(rrd, *, log, params, method, log_path, output: _Output | None, max_samples=None):
    """Estimate and write the recording, sending each part as soon as it exists; the recording and the file
    ``output`` (if any) are renamed into place together, or neither is.

    Rerun encodes what it has been sent in background threads, so the
    measured channels are encoded while the observers run, the estimates
    while the references are computed, and everything while the table is
    written.
    """
    from ..files import atomic_paths
    from ..observers.run import estimate
    from ..outputs.rrd import (
        DEFAULT_MAX_SAMPLES,
        RrdWriter,
        axis_ranges,
        gain_group,
        measured_group,
        panels_for,
        quantity_groups,
        recording_id_for,
        run_documents,
    )
    from ..references import build_references

    outs = [rrd] if output is None else [rrd, output.path]
    # the estimates and their errors first: the layout saved with the recording opens each panel on its range
    est = estimate(log, params, method=method)
    est.check_finite(source=str(log_path))
    references = build_references(log, params)
    groups = quantity_groups(log, est, references)
    with atomic_paths(outs, inputs=[log_path]) as tmps, \
            RrdWriter(rrd, time=log.time, recording_id=recording_id_for(log_path),
                      panels=panels_for(method, log.channels), ranges=axis_ranges(est, groups, log.time),
                      documents=("/info/run", "/info/parameters"), inputs=[log_path],
                      max_samples=max_samples or DEFAULT_MAX_SAMPLES, into=tmps[0]) as writer:  # fmt: skip
        writer.send(measured_group(log))
        gain = gain_group(est)
        if gain is not None:
            writer.send(gain)
        for group in groups:
            writer.send(group)
        docs = run_documents(log=log, params=params, method=method, log_path=log_path, references=references)
        for entity, text in docs.items():
            writer.document(entity, text)
        written = None if output is None else output.write_whole(est, into=tmps[1])
    return est, written


