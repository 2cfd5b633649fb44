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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import DataError
from .log import Log
from .metrics import METRICS, QuantityMetrics, compute_metrics, lag_grid
from .observers.methods import DEFAULT_METHOD, METHODS, get_method
from .observers.run import Estimates
from .params import Params, load_params
from .quantities import BESIDE, ESTIMATED, UNITS
from .references import DerivativeSettings, References
from .settings import Segment, ValidationSettings
from .streaming import NotStreamable, runs_in_blocks
from .streaming import check_finite as _check_finite

if TYPE_CHECKING:
    from .identify import EquationResidual
    from .io import ReadOptions


@dataclass(frozen=True, kw_only=True, eq=False)
class Trace:
    """An estimate and its reference on one time base (the evaluation window), for plots.

    Attributes
    ----------
    time : ndarray, shape (m,)
        [s].
    estimate, reference : ndarray, shape (m,)
        In the quantity's SI unit.
    """

    time: np.ndarray
    estimate: np.ndarray
    reference: np.ndarray

    def decimated(self, max_points: int) -> Trace:
        """At most about ``max_points`` samples: each bucket's extremes of the estimate, the reference and the error.

        See :mod:`epslog.outputs.decimate`: the error, ``estimate - reference``
        at the kept samples, keeps its extremes exactly, so a plot of it spans
        what the metrics' ``max_abs`` says.
        """
        if self.time.size <= max_points:
            return self
        from .outputs.decimate import decimate

        kept = decimate(self.time, (self.estimate, self.reference, self.estimate - self.reference),
                        max_points=max_points)  # fmt: skip
        return Trace(time=kept.time, estimate=kept.values[:, 0], reference=kept.values[:, 1])


@dataclass(frozen=True, kw_only=True)
class SegmentResult:
    """The metrics over one segment.

    Attributes
    ----------
    segment : Segment
        As asked.
    window : (float, float)
        The times [s] of the segment's first and last samples.
    quantities : dict of str to QuantityMetrics
        By quantity.
    """

    segment: Segment
    window: tuple[float, float]
    quantities: dict[str, QuantityMetrics]


@dataclass(frozen=True, kw_only=True)
class ReconstructionCheck:
    """How well ``T_d_ref`` of eq. (1a) agrees with a log's ``driver_torque`` channel.

    Attributes
    ----------
    source : str
        How ``T_d_ref`` was computed.
    metrics : QuantityMetrics
        ``T_d_ref`` as the "estimate" against the channel, over the window.
    max_abs_over_peak : float
        ``max |T_d_ref - T_d|`` over ``max |T_d|`` in the window [-].
    """

    source: str
    metrics: QuantityMetrics
    max_abs_over_peak: float

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"source": self.source, "max_abs_over_peak": _finite(self.max_abs_over_peak),
                "vs_channel": self.metrics.to_dict()}  # fmt: skip


@dataclass(frozen=True, kw_only=True, eq=False)
class ValidationResult:
    """What :func:`validate_log` found for one log.

    Attributes
    ----------
    log : str
        The log's path (or description).
    method : str
        The estimator (:data:`epslog.observers.methods.METHODS`).
    params_source : str
        Where the parameters came from.
    settings : ValidationSettings
        How the log was validated.
    window : (float, float)
        Evaluation window [s], in the log's time.
    quantities : dict of str to QuantityMetrics
        Metrics by quantity, over the window (see the module docstring).
    references : dict of str to str
        Where each quantity's reference came from.
    ground_truth : tuple of str
        The quantities whose reference is ground truth (a simulation's, or a
        measured driver torque), not one of the testbed's references.
    missing : dict of str to str
        Quantities without a reference, and why.
    segments : dict of str to SegmentResult
        Metrics over the segments asked for, by name.
    reconstruction : ReconstructionCheck or None
        ``T_d_ref`` against the ``driver_torque`` channel, where there is one.
    derivative : DerivativeSettings
        The Savitzky-Golay differentiator behind ``T_d_ref``.
    traces : dict of str to Trace
        Estimate and reference by quantity over the evaluation window (not
        part of the JSON).
    samples : int
        Samples in the log.
    window_samples : int
        Samples in the evaluation window (the log's from ``skip`` seconds on).
    estimates : Estimates or None
        The observer outputs (not part of the JSON).
    reference_set : References or None
        The references built from the log (not part of the JSON).
    residuals : dict of str to EquationResidual
        The residuals of eqs. (13) and (1b) over the window with the
        parameters in use, where the log has their channels
        (:func:`epslog.identify.equation_residuals`): whether the parameters
        fit the log at all.
    """

    log: str
    method: str
    params_source: str
    settings: ValidationSettings
    window: tuple[float, float]
    quantities: dict[str, QuantityMetrics]
    references: dict[str, str]
    missing: dict[str, str]
    segments: dict[str, SegmentResult] = field(default_factory=dict)
    ground_truth: tuple[str, ...] = ()
    reconstruction: ReconstructionCheck | None = None
    derivative: DerivativeSettings | None = None
    traces: dict[str, Trace] = field(default_factory=dict)
    samples: int = 0
    window_samples: int = 0
    estimates: Estimates | None = field(default=None, repr=False)
    reference_set: References | None = field(default=None, repr=False)
    residuals: dict[str, EquationResidual] = field(default_factory=dict)

    @property
    def skip(self) -> float:
        """The start-up transient skipped [s] (``settings.skip``)."""
        return self.settings.skip

    def metric(self, quantity: str, metric: str, *, segment: str | None = None) -> float | None:
        """The value of ``quantity.metric`` (over ``segment``), ``None`` if undefined.

        Raises
        ------
        KeyError
            The quantity (or segment) has no metrics in this result.
        """
        table = self.quantities if segment is None else self.segments[segment].quantities
        return table[quantity].value(metric)

    def to_dict(self) -> dict:
        """The JSON form: ``{"log", "method", "window", "quantities": {...}, ...}``."""
        return {
            "log": self.log,
            "method": self.method,
            "params": self.params_source,
            "settings": self.settings.to_dict(),
            "window": [self.window[0], self.window[1]],
            "samples": self.samples,
            "window_samples": self.window_samples,
            "quantities": {q: m.to_dict() for q, m in self.quantities.items()},
            "units": {q: UNITS[q] for q in self.quantities},
            "references": dict(self.references),
            "ground_truth": list(self.ground_truth),
            "missing": dict(self.missing),
            "segments": {
                name: {"start": _finite(s.segment.start), "end": _finite(s.segment.end),
                       "window": [s.window[0], s.window[1]],
                       "quantities": {q: m.to_dict() for q, m in s.quantities.items()}}
                for name, s in self.segments.items()
            },  # fmt: skip
            "reconstruction": None if self.reconstruction is None else self.reconstruction.to_dict(),
            "derivative": None if self.derivative is None else self.derivative.to_dict(),
            "residuals": {eq: r.to_dict() for eq, r in self.residuals.items()},
            "definitions": {
                **METRICS,
                "window": "evaluation window [t0, t1] in the log's time [s]; starts settings.skip after the first sample",
                "window_samples": "samples in the evaluation window (samples: in the log)",
                "band": "tolerance band half-width [unit] of in_band and convergence_s",
            },
        }

    def write_json(
        self, path: str | Path, *, inputs: Iterable[str | Path] = (), extra: Mapping[str, object] | None = None
    ) -> Path:
        """Write :meth:`to_dict` (and the keys of ``extra``) as JSON to ``path``.

        Written atomically, never over one of ``inputs``.
        """
        from .files import write_json

        return write_json(path, {**self.to_dict(), **(extra or {})}, inputs=inputs)

    def decimated(self, max_points: int = 2000) -> ValidationResult:
        """A copy for reports: traces of at most about ``max_points`` samples each, and no whole-log arrays.

        The estimates and the reference set (every sample of the log) are
        left out: a batch keeps one such result per log, and a worker sends
        it to the parent process.
        """
        traces = {q: t.decimated(max_points) for q, t in self.traces.items()}
        return replace(self, traces=traces, estimates=None, reference_set=None)

    def references_line(self) -> str:
        """Which quantities were validated against ground truth and which against the testbed's references."""
        truth = [q for q in self.quantities if q in self.ground_truth]
        testbed = [q for q in self.quantities if q not in self.ground_truth]
        parts = ([f"against ground truth: {', '.join(truth)}"] if truth else []) + (
            [f"against the testbed's references: {', '.join(testbed)}"] if testbed else [])
        return "; ".join(parts or ["no quantity has a reference"]) + " (the references below)"

    def format_table(self) -> str:
        """A readable text table: one column per quantity, one row per metric."""
        lines = [
            f"{self.log}: method {self.method}, window {self.window[0]:.3f} to {self.window[1]:.3f} s "
            f"(first {self.skip:g} s skipped): {self.window_samples} of the log's {self.samples} samples"
        ]
        lines.append("  " + self.references_line())
        lines.extend(_metric_table(self.quantities))
        for name, seg in self.segments.items():
            lines.append("")
            lines.append(f"segment {name}: {seg.window[0]:.3f} to {seg.window[1]:.3f} s")
            lines.extend(_metric_table(seg.quantities))
        lines.append("")
        lines.append("references:")
        for q, src in self.references.items():
            lines.append(f"  {q}: {src}")
        for q, why in self.missing.items():
            lines.append(f"  {q}: missing, {why}")
        if self.reconstruction is not None:
            rc = self.reconstruction
            lines.append(
                f"  T_d_ref of eq. (1a) against the driver_torque channel: RMSE {rc.metrics.rmse:.4g} Nm, "
                f"max |error| {rc.metrics.max_abs:.4g} Nm = {100 * rc.max_abs_over_peak:.2f} % of the peak "
                f"{rc.metrics.peak:.4g} Nm"
            )
        from .identify import RESIDUAL_LIMITS

        for eq, r in self.residuals.items():
            lines.append(
                f"  residual of eq. ({eq}) with these parameters: RMS {r.rms:.4g} {r.unit} = "
                f"{100 * r.relative:.2f} % of its terms (offset {r.offset:.4g} {r.unit})"
                + (": the parameters do not fit this log" if r.relative > RESIDUAL_LIMITS[eq] else "")
            )
        lines.append(
            "nrmse = RMSE / peak-to-peak range of the reference; nrmse_peak = RMSE / max |reference|; "
            "lag_s > 0: the estimate lags behind;"
        )
        lines.append(
            "convergence_s: time from the first sample until |error| first stays inside the band for 1 s "
            "(- if never); in_band: share of samples inside it; estimate ~ gain * reference + offset."
        )
        return "\n".join(lines)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _fmt(v: float | int | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def _metric_table(quantities: Mapping[str, QuantityMetrics]) -> list[str]:
    if not quantities:
        return ["  (no quantity has a reference)"]
    rows = [("metric", *quantities), ("unit", *(UNITS[q] for q in quantities))]
    for metric in (*METRICS, "band", "peak", "n"):
        rows.append((metric, *(_fmt(getattr(m, metric)) for m in quantities.values())))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
            for r in rows]  # fmt: skip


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
    from .observers.run import estimate
    from .references import build_references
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
    from .identify import equation_residuals
    from .settings import IdentifySettings

    filt = IdentifySettings(deriv_window=settings.deriv_window, deriv_order=settings.deriv_order)
    return equation_residuals(log, params, window=slice(first, None), settings=filt)


def _validate_in_blocks(log: Log, params: Params, *, method: str, settings: ValidationSettings, source: str,
                        block: int) -> ValidationResult | None:  # fmt: skip
    """:func:`validate_log` of a log in memory, computed block by block (:mod:`epslog.streaming`).

    ``None`` where the method does not run on this log in blocks (the Kalman filter on a log with gaps).
    """
    from .streaming import validate_memory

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
    from .files import check_output_folder

    for out in (json_path, rrd):  # a folder missing or read-only: said before the log is read
        if out is not None:
            check_output_folder(out)
    params = params if isinstance(params, Params) else load_params(params)
    settings = settings if settings is not None else ValidationSettings()
    if rrd is None:  # a long Parquet log block by block, in bounded memory (epslog.streaming)
        from .settings import DEFAULT_TRACE_POINTS
        from .streaming import validate_parquet

        blocks = validate_parquet(path, params, method=method, settings=settings, read=read,
                                  trace_points=DEFAULT_TRACE_POINTS if trace_points is None else trace_points)
        if blocks is not None:
            result = _from_blocks(blocks, params=params, method=method, settings=settings, source=str(path))
            if json_path is not None:
                result.write_json(json_path, inputs=[path])
            return result
    from .io import read_log

    log = read_log(path, read)
    result = validate_log(log, params, method=method, settings=settings, name=str(path))
    if json_path is not None:
        result.write_json(json_path, inputs=[path])
    if rrd is not None:
        from .api import write_run_rrd
        from .outputs.rrd import metrics_markdown

        write_run_rrd(
            rrd, log=log, estimates=result.estimates, params=params, method=method, log_path=path,
            references=result.reference_set, metrics_markdown=metrics_markdown(result), max_samples=rrd_max_samples,
        )  # fmt: skip
    return result


# --- every method side by side (``validate --method all``) -----------------------------------

#: The metrics of the side-by-side table, and the one that picks the best method.
COMPARE_METRICS = ("rmse", "nrmse_peak", "max_abs", "bias", "lag_s", "r2")
BEST_BY = "rmse"


@dataclass(frozen=True, kw_only=True, eq=False)
class MethodComparison:
    """Every method validated on one log.

    Attributes
    ----------
    results : dict of str to ValidationResult
        By method, in the order run.
    best : dict of str to str
        By quantity, the method with the smallest RMSE.
    causal_best : dict of str to str
        By quantity, the best of the causal methods, those an ECU could run
        (:attr:`epslog.observers.methods.Method.causal`).
    """

    results: dict[str, ValidationResult]
    best: dict[str, str]
    causal_best: dict[str, str]

    def to_dict(self) -> dict:
        """JSON form: ``{"log", "window", "best", "causal_best", "methods": {method: <validate JSON>}}``."""
        first = next(iter(self.results.values()))
        return {
            "log": first.log,
            "window": [first.window[0], first.window[1]],
            "best_by": BEST_BY,
            "best": dict(self.best),
            "causal_best": dict(self.causal_best),
            "methods": {m: r.to_dict() for m, r in self.results.items()},
        }

    def write_json(self, path: str | Path, *, inputs: Iterable[str | Path] = (),
                   extra: Mapping[str, object] | None = None) -> Path:  # fmt: skip
        """Write :meth:`to_dict` (and ``extra``) as JSON, atomically, never over one of ``inputs``."""
        from .files import write_json

        return write_json(path, {**self.to_dict(), **(extra or {})}, inputs=inputs)

    def format_table(self) -> str:
        """One table: a block of rows per quantity, a row per method; ``*`` marks the best."""
        first = next(iter(self.results.values()))
        lines = [
            f"{first.log}: every method, window {first.window[0]:.3f} to {first.window[1]:.3f} s "
            f"(first {first.skip:g} s skipped): {first.window_samples} of the log's {first.samples} samples; "
            f"* = smallest {BEST_BY}"
        ]
        rows = [("quantity", "", "method", *COMPARE_METRICS)]
        for q in first.quantities:
            for i, (m, r) in enumerate(self.results.items()):
                metrics = r.quantities.get(q)
                values = [_fmt(metrics.value(k)) if metrics else "-" for k in COMPARE_METRICS]
                label = f"{q} [{UNITS[q]}]" if i == 0 else ""
                rows.append((label, "*" if self.best.get(q) == m else "", m, *values))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        for row in rows:
            cells = [row[0].ljust(widths[0]), row[1].rjust(1), row[2].ljust(widths[2])]
            cells += [c.rjust(w) for c, w in zip(row[3:], widths[3:])]
            lines.append("  " + " ".join(cells))
        lines.append("")
        lines.append("references: " + "; ".join(f"{q}: {src}" for q, src in first.references.items()))
        offline = [m for m in self.results if not get_method(m).causal]
        if offline:
            lines.append(f"{', '.join(offline)}: offline only (it sees the future); the causal methods are those "
                         "an ECU can run.")  # fmt: skip
        return "\n".join(lines)


def compare_methods(log: Log, params: Params, *, methods: Sequence[str] = tuple(METHODS),
                    settings: ValidationSettings | None = None, name: str | None = None) -> MethodComparison:  # fmt: skip
    """:func:`validate_log` with each of ``methods`` on ``log``; the best per quantity, and the best causal one."""
    results = {m: validate_log(log, params, method=m, settings=settings, name=name) for m in methods}

    def best_of(candidates):
        out = {}
        for q in next(iter(results.values())).quantities:
            scored = [(results[m].quantities[q].value(BEST_BY), m) for m in candidates]
            scored = [(v, m) for v, m in scored if v is not None]
            if scored:
                out[q] = min(scored)[1]
        return out

    causal = [m for m in methods if get_method(m).causal]
    return MethodComparison(results=results, best=best_of(methods), causal_best=best_of(causal))


def compare_file(path: str | Path, *, params: Params | str | Path | None = None,
                 settings: ValidationSettings | None = None, read: ReadOptions | None = None,
                 methods: Sequence[str] = tuple(METHODS)) -> MethodComparison:  # fmt: skip
    """Read a log once and run :func:`compare_methods` on it."""
    from .io import read_log

    params = params if isinstance(params, Params) else load_params(params)
    return compare_methods(read_log(path, read), params, methods=methods, settings=settings, name=str(path))
