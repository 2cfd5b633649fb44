"""Validation of the observers against a log's references: what ``epslog validate`` does.

:func:`validate_log` runs the observers over a log, builds the references
(:mod:`epslog.references`), and computes the error metrics
(:mod:`epslog.metrics`) of each estimated quantity that has a reference:

``rack_force``
    ``F_hat`` against ``rack_force_true`` (simulated ground truth) where the
    log has it, else against the rack force sensor.
``driver_torque``
    ``T_d_hat`` against the log's ``driver_torque`` channel where it has one
    (measured, or simulated ground truth), else against ``T_d_ref`` from
    eq. (1a).
``shaft_velocity``
    ``omega_t_hat`` against the ``shaft_velocity`` channel (simulated ground
    truth) where the log has it, else against ``motor_velocity / r_m``.
``driver_torque_1a``, ``rack_force_sensor``, ``shaft_velocity_motor``
    Only for logs with ground truth: the same estimates against the
    testbed's references (eq. (1a), the force sensor, the motor velocity),
    i.e. what a testbed without the truth would report; the
    reconstruction's own error against the driver torque channel is
    reported in :attr:`ValidationResult.reconstruction`.

The metrics are computed over the evaluation window from ``skip`` seconds
after the first sample to the last (the start-up transient is skipped;
the convergence time is measured from the first sample), and over named
segments of the log's time when asked.  The tolerance band of ``in_band``
and ``convergence_s`` is ``band`` (default 5 %) of the reference's largest
magnitude over the window unless given in SI units per quantity.  How a log
is validated travels as one :class:`~epslog.settings.ValidationSettings`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError
from ..log import Log
from ..metrics import compute_metrics, lag_grid
from ..observers.methods import DEFAULT_METHOD
from ..observers.run import Estimates
from ..params import Params, load_params
from ..quantities import BESIDE, ESTIMATED
from ..references import References
from .blocks import NotStreamable, runs_in_blocks
from .blocks import check_finite as _check_finite
from .result import ReconstructionCheck, SegmentResult, Trace, ValidationResult
from .settings import Segment, ValidationSettings

if TYPE_CHECKING:
    from ..io import ReadOptions


def validate_log(
    log: Log,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    settings: ValidationSettings | None = None,
    name: str | None = None,
    block: int | None = None,
) -> ValidationResult:
    """Run the estimator over ``log`` and compute its error metrics against the log's references.

    Parameters
    ----------
    log : Log
        Needs the observers' channels; ``rack_force``, ``motor_velocity``
        and ``driver_torque`` add references.
    params : Params
        Plant parameters, observer bounds, ``[kalman]`` noise levels.
    method : str
        The estimator (:data:`epslog.observers.methods.METHODS`).
    settings : ValidationSettings, optional
        Window, segments, tolerance bands, the differentiator of ``T_d_ref``;
        the defaults of :class:`~epslog.settings.ValidationSettings` if not given.
    name : str, optional
        How the log is named in the result (its ``source`` by default).
    block : int, optional
        Compute it ``block`` samples at a time, as for a long file
        (:mod:`epslog.streaming`: the metrics to round-off, decimated traces,
        no estimates); ignored where the method cannot run so on this log.

    Returns
    -------
    ValidationResult

    Raises
    ------
    EpslogError
        Unknown method, a channel missing, non-finite reference values, a
        window or segment without samples.
    """
    from ..observers.run import estimate
    from ..references import build_references
    settings = settings if settings is not None else ValidationSettings()
    source = name or log.source
    if len(log) < 3:
        raise DataError(f"{source}: {len(log)} samples, too few to validate")
    if block is not None and runs_in_blocks(method):
        result = _validate_in_blocks(log, params, method=method, settings=settings, source=source, block=block)
        if result is not None:  # else the whole-log path
            return result
    est = estimate(log, params, method=method)
    estimates = _checked_estimates(est, source)
    refs = build_references(log, params, window_s=settings.deriv_window, polyorder=settings.deriv_order)
    first, t = _window_start(log, settings.skip, source), log.time
    window = (float(t[first]), float(t[-1]))
    pairs = _pairs(estimates, refs, source)
    bands = {q: _band(r[first:], q, settings) for q, (_, r, _) in pairs.items()}
    grid = lag_grid(t[first:])  # the lag's resampling, shared by every quantity over the window
    quantities = {q: compute_metrics(t, e, r, band=bands[q], window=window, max_lag_s=settings.max_lag, grid=grid)
                  for q, (e, r, _) in pairs.items()}  # fmt: skip
    return ValidationResult(
        log=source,
        method=method,
        params_source=params.source,
        settings=settings,
        window=window,
        quantities=quantities,
        references={q: src for q, (_, _, src) in pairs.items()},
        ground_truth=tuple(q for q in pairs if q in refs.references and refs.references[q].truth),
        missing=dict(refs.missing),
        segments={seg.name: _segment_result(seg, t, pairs, bands, settings, source) for seg in settings.segments},
        reconstruction=_reconstruction_check(refs, t, window, bands, settings, grid),
        derivative=refs.derivative,
        traces={q: Trace(time=t[first:], estimate=e[first:], reference=r[first:]) for q, (e, r, _) in pairs.items()},
        samples=len(log),
        window_samples=len(log) - first,
        estimates=est,
        reference_set=refs,
        residuals=_residuals(log, params, first, settings),
    )


def _checked_estimates(est: Estimates, source: str) -> dict[str, np.ndarray]:
    """The estimated quantities by name; a non-finite estimate is an error naming its first bad sample."""
    estimates = {q: getattr(est, q) for q in ESTIMATED}
    for q, values in estimates.items():
        _check_finite(values, source=source, channel=q, what="estimate")
    return estimates


def _residuals(log: Log, params: Params, first: int, settings: ValidationSettings) -> dict:
    from ..references.residuals import equation_residuals

    return equation_residuals(log, params, window=slice(first, None), window_s=settings.deriv_window,
                              polyorder=settings.deriv_order)


def _validate_in_blocks(log: Log, params: Params, *, method: str, settings: ValidationSettings, source: str,
                        block: int) -> ValidationResult | None:  # fmt: skip
    """:func:`validate_log` of a log in memory, computed block by block (:mod:`epslog.streaming`).

    ``None`` where the method does not run on this log in blocks (the Kalman filter on a log with gaps).
    """
    from .blocks import validate_memory

    try:
        blocks = validate_memory(log, params, method=method, settings=settings, source=source, block=block)
    except NotStreamable:
        return None
    return _from_blocks(blocks, params=params, method=method, settings=settings, source=source)


def _from_blocks(blocks, *, params: Params, method: str, settings: ValidationSettings, source: str) -> ValidationResult:
    """The :class:`ValidationResult` of :func:`epslog.streaming.validate_blocks`' metrics."""
    refs = blocks.references_set
    recon = blocks.reconstruction
    return ValidationResult(
        log=source, method=method, params_source=params.source, settings=settings, window=blocks.window,
        quantities=blocks.quantities, references=blocks.references, missing=dict(refs.missing),
        segments={seg.name: SegmentResult(segment=seg, window=blocks.segments[seg.name][0],
                                          quantities=blocks.segments[seg.name][1]) for seg in settings.segments},
        reconstruction=None if recon is None else ReconstructionCheck(
            source=refs.reconstruction.source, metrics=recon,
            max_abs_over_peak=recon.max_abs / recon.peak if recon.peak > 0 else math.nan),
        derivative=refs.derivative, samples=blocks.samples, window_samples=blocks.window_samples,
        traces={q: Trace(time=t, estimate=e, reference=r) for q, (t, e, r) in blocks.traces.items()},
    )  # fmt: skip


def _window_start(log: Log, skip: float, source: str) -> int:
    """The first sample of the evaluation window, ``skip`` seconds after the first."""
    t = log.time
    first = int(np.searchsorted(t, float(t[0]) + skip, "left"))  # the window: t[first:] (time increases)
    if t.size - first < 3:
        raise DataError(
            f"{source}: skipping the first {skip:g} s leaves {t.size - first} samples "
            f"(the log lasts {log.duration:.3f} s); use a shorter --skip"
        )
    return first


def _pairs(estimates: Mapping[str, np.ndarray], refs: References,
           source: str) -> dict[str, tuple[np.ndarray, np.ndarray, str]]:  # fmt: skip
    """Each validated quantity's (estimate, reference, where the reference comes from), in output order."""
    pairs: dict[str, tuple[np.ndarray, np.ndarray, str]] = {}
    for q in ESTIMATED:
        ref = refs.references.get(q)
        if ref is None:
            continue
        _check_finite(ref.values, source=source, channel=ref.channel or q, what="channel")
        pairs[q] = (estimates[q], ref.values, ref.source)
    for name, ref in refs.beside.items():
        _check_finite(ref.values, source=source, channel=ref.channel or name, what="channel")
        pairs[name] = (estimates[BESIDE[name]], ref.values, ref.source)
    return pairs


def _band(reference: np.ndarray, quantity: str, settings: ValidationSettings) -> float:
    """The tolerance band of ``quantity``: given, else a share of the reference's peak over the window."""
    band = settings.tolerance(quantity)
    if band is None:
        peak = float(np.max(np.abs(reference)))
        band = settings.band * peak if peak > 0 else settings.band
    return band


def _segment_result(seg: Segment, t: np.ndarray, pairs, bands: Mapping[str, float], settings: ValidationSettings,
                    source: str) -> SegmentResult:  # fmt: skip
    """The metrics over one segment of the log's time."""
    sel = (t >= seg.start) & (t <= seg.end)
    count = int(np.count_nonzero(sel))
    if count < 3:
        raise DataError(
            f"{source}: segment '{seg.name}' holds {count} sample{'s' if count != 1 else ''} "
            f"(the log spans {t[0]:.3f} to {t[-1]:.3f} s)"
        )
    ts = t[sel]
    grid = lag_grid(ts)
    return SegmentResult(
        segment=seg,
        window=(float(ts[0]), float(ts[-1])),
        quantities={q: compute_metrics(ts, e[sel], r[sel], band=bands[q], max_lag_s=settings.max_lag, grid=grid)
                    for q, (e, r, _) in pairs.items()},  # fmt: skip
    )


def _reconstruction_check(refs: References, t: np.ndarray, window, bands, settings: ValidationSettings,
                          grid) -> ReconstructionCheck | None:  # fmt: skip
    """``T_d_ref`` of eq. (1a) against the log's ``driver_torque`` channel, where it has one."""
    if refs.reconstruction is None:
        return None
    truth = refs.references["driver_torque"].values
    m = compute_metrics(t, refs.reconstruction.values, truth, band=bands["driver_torque"], window=window,
                        max_lag_s=settings.max_lag, grid=grid)  # fmt: skip
    return ReconstructionCheck(source=refs.reconstruction.source, metrics=m,
                               max_abs_over_peak=m.max_abs / m.peak if m.peak > 0 else math.nan)  # fmt: skip


def validate_file(
    path: str | Path,
    *,
    params: Params | str | Path | None = None,
    method: str = DEFAULT_METHOD,
    settings: ValidationSettings | None = None,
    read: ReadOptions | None = None,
    json_path: str | Path | None = None,
    rrd: str | Path | None = None,
    rrd_max_samples: int | None = None,
    trace_points: int | None = None,
) -> ValidationResult:
    """Read a log and validate the estimator on it (see :func:`validate_log`).

    Parameters
    ----------
    path : str or Path
        The log file (any format :func:`epslog.io.read_log` reads).
    params : Params or path, optional
        A parameter set, or a parameter file over the built-in preset.
    method : str
        The estimator (:data:`epslog.observers.methods.METHODS`).
    settings : ValidationSettings, optional
        How to validate (defaults if not given).
    read : ReadOptions, optional
        How to read the log (channel map, resampling, ...).
    json_path : str or Path, optional
        Where to write the result's JSON form (atomically, never over the log).
    rrd : str or Path, optional
        Where to write a Rerun recording of the run, with the metrics table.
    rrd_max_samples : int, optional
        Longest log recorded sample by sample (see :class:`epslog.outputs.rrd.RrdWriter`).
    trace_points : int, optional
        For a log validated block by block (:mod:`epslog.streaming`), the
        samples its traces keep (decimated as :meth:`ValidationResult.decimated`
        does; :data:`epslog.settings.DEFAULT_TRACE_POINTS` by default); a log
        read whole keeps every sample of the window.
    """
    from ..files import check_output_folder

    for out in (json_path, rrd):  # a folder missing or read-only: said before the log is read
        if out is not None:
            check_output_folder(out)
    params = params if isinstance(params, Params) else load_params(params)
    settings = settings if settings is not None else ValidationSettings()
    if rrd is None:  # a long Parquet log block by block, in bounded memory (epslog.streaming)
        from .blocks import validate_parquet
        from .settings import DEFAULT_TRACE_POINTS

        blocks = validate_parquet(path, params, method=method, settings=settings, read=read,
                                  trace_points=DEFAULT_TRACE_POINTS if trace_points is None else trace_points)
        if blocks is not None:
            result = _from_blocks(blocks, params=params, method=method, settings=settings, source=str(path))
            if json_path is not None:
                result.write_json(json_path, inputs=[path])
            return result
    from ..io import read_log

    log = read_log(path, read)
    result = validate_log(log, params, method=method, settings=settings, name=str(path))
    if json_path is not None:
        result.write_json(json_path, inputs=[path])
    if rrd is not None:
        from ..outputs.rrd import write_run_rrd
        from .result import metrics_markdown

        write_run_rrd(
            rrd, log=log, estimates=result.estimates, params=params, method=method, log_path=path,
            references=result.reference_set, metrics_markdown=metrics_markdown(result), max_samples=rrd_max_samples,
        )  # fmt: skip
    return result
