"""``epslog estimate``: a log read, the estimator run, the estimates written (:func:`estimate_file`).

The table is written one row group at a time where the estimator runs block
by block, so that memory holds the log and one block; a Rerun recording is
sent part by part as each exists.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import OptionError
from ..io.inputs import check_command_outputs
from ..log import REQUIRED, Log
from ..observers.estimates import Estimates
from ..observers.methods import DEFAULT_METHOD, get_method
from ..params import Params, load_params

if TYPE_CHECKING:
    from ..io import ReadOptions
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
        The table written, if any.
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
) -> EstimateResult:
    """Read a log, run the observers, and write the estimates.

    Parameters
    ----------
    log_path : str or Path
        The log, in any format :func:`epslog.io.read_log` reads.
    output : str or Path, optional
        Where to write the estimate table (``.parquet`` or ``.csv``); the
        columns are ``time``, ``driver_torque_est`` [Nm],
        ``shaft_velocity_est`` [rad/s], ``rack_force_est`` [N], ``kappa5``.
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
        no ``rrd``, they are computed and written a row group at a time, only
        the current block held beside the log (the result's ``estimates`` is
        then ``None``): the CLI's way.  The table is the same, bit for bit.
    rrd_max_samples : int, optional
        Longest log recorded sample by sample, else a min/max-per-bucket overview (:mod:`epslog.outputs.rrd`).
    sensors : SensorSettings, optional
        The log's hands-off windows, where the torque sensor's offset is
        measured (it wins over the parameter file's); the parameter file's
        ``[sensors.<channel>]`` offsets and delays are applied either way.
    """
    from ..observers.run import estimate, preload
    from ..outputs.tables import TABLE_SUFFIXES, write_table

    get_method(method)
    loading = preload(method)  # the compiled kernel loads while the log is read
    if rrd is not None:
        from ..outputs.rrd import panels_for
        from ..outputs.rrd import preload as preload_rerun

        preload_rerun(panels_for(method), ("/info/run", "/info/parameters"))  # and rerun, for the recording
    _check_estimate_outputs(output, rrd, TABLE_SUFFIXES, log_path=log_path, params=params, read=read)
    params = params if isinstance(params, Params) else load_params(params)
    # the estimate needs the required channels only; the recording shows the references too
    shown = ("rack_force", "motor_velocity", "driver_torque", "shaft_velocity", "rack_force_true")
    channels = REQUIRED if rrd is None else (*REQUIRED, *shown)
    log, corrections = _read_corrected(log_path, read, params, sensors, channels)
    loading.join()
    meta = {"epslog.method": method, "epslog.log": str(log_path), "epslog.params": params.to_toml()}

    def write_output(est, into=None):
        return None if output is None else write_table(output, est.columns(), inputs=[log_path], metadata=meta,
                                                       units=Estimates.UNITS, into=into)  # fmt: skip

    if rrd is None and output is not None and not keep_estimates:
        est, written = None, _stream_table(output, log, params, method=method, meta=meta, log_path=log_path)
    elif rrd is None:
        est = estimate(log, params, method=method)
        est.check_finite(source=str(log_path))
        written = write_output(est)
    else:
        est, written = _estimate_with_rrd(rrd, log=log, params=params, method=method, log_path=log_path,
                                          output=output, write_output=write_output,
                                          max_samples=rrd_max_samples)  # fmt: skip
    return EstimateResult(log=log, estimates=est, params=params, output=written, corrections=corrections,
                          clocks=_clocks(log, method))


def _stream_table(output, log: Log, params: Params, *, method: str, meta: dict, log_path) -> Path:
    """Estimate ``log`` a row group at a time, each written as it is made; a block that diverged writes nothing."""
    from ..observers.run import iter_estimate
    from ..outputs.tables import ROW_GROUP_ROWS, open_table

    with open_table(output, Estimates.COLUMNS, inputs=[log_path], metadata=meta, units=Estimates.UNITS) as table:
        row = 0
        for block in iter_estimate(log, params, method=method, block=ROW_GROUP_ROWS):
            block.check_finite(source=str(log_path), offset=row)
            table.write(block.columns())
            row += block.time.size
    return Path(output)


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
    recorded, or, for a method that takes each sample at its own instant, those the file resampled."""
    from ..observers.clocks import clock_note, recorded_inputs

    own_clocks = get_method(method).own_clocks
    if recorded_inputs(log.recorded) or not own_clocks:
        return clock_note(log.time, log.recorded, method=method, own_clocks=own_clocks)
    from ..observers.kalman_events import input_samples

    samples, how = input_samples(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                                 restarts=log.restarts)  # fmt: skip
    return clock_note(log.time, samples, method=method, own_clocks=True, resampled=how == "resampled")


def _check_estimate_outputs(output, rrd, suffixes, *, log_path, params, read) -> None:
    """Refuse, before the log is read, an output of an unknown kind, in a missing or read-only folder, or over
    one of the command's inputs (the log, the parameter file, the map and its DBC files)."""
    if output is not None and Path(output).suffix.lower() not in suffixes:
        raise OptionError(f"{output}: unknown output format '{Path(output).suffix}' (use .parquet or .csv)")
    if rrd is not None and Path(rrd).suffix.lower() != ".rrd":
        raise OptionError(f"{rrd}: a Rerun recording must end in .rrd")
    check_command_outputs((output, rrd), logs=[log_path], params=params, read=read)


def _estimate_with_rrd(rrd, *, log, params, method, log_path, output, write_output, max_samples=None):
    """Estimate and write the recording, sending each part as soon as it exists; the recording and the table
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
        gain_group,
        measured_group,
        panels_for,
        quantity_groups,
        recording_id_for,
        run_documents,
    )
    from ..references import build_references

    outs = [rrd] if output is None else [rrd, output]
    with atomic_paths(outs, inputs=[log_path]) as tmps, \
            RrdWriter(rrd, time=log.time, recording_id=recording_id_for(log_path), panels=panels_for(method),
                      documents=("/info/run", "/info/parameters"), inputs=[log_path],
                      max_samples=max_samples or DEFAULT_MAX_SAMPLES, into=tmps[0]) as writer:  # fmt: skip
        writer.send(measured_group(log))
        est = estimate(log, params, method=method)
        est.check_finite(source=str(log_path))
        gain = gain_group(est)
        if gain is not None:
            writer.send(gain)
        references = build_references(log, params)
        for group in quantity_groups(log, est, references):
            writer.send(group)
        docs = run_documents(log=log, params=params, method=method, log_path=log_path, references=references)
        for entity, text in docs.items():
            writer.document(entity, text)
        written = write_output(est, into=tmps[1] if output is not None else None)
    return est, written


