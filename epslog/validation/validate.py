"""Validation of the estimators against a log's references: what ``epslog validate`` does.

:func:`validate_log` runs an estimator over a log, builds the references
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

It also reports the residuals of eqs. (13) and (1b) with the parameters in
use (:mod:`epslog.references.residuals`): whether they fit the log at all.

The metrics are computed over the evaluation window from ``skip`` seconds
after the first sample to the last (the start-up transient is skipped;
the convergence time is measured from the first sample), and over named
segments of the log's time when asked.  The tolerance band of ``in_band``
and ``convergence_s`` is ``band`` (default 5 %) of the reference's largest
magnitude over the window unless given in SI units per quantity.

There is one path: the log's blocks (:mod:`.blocks`) into one accumulator
(:mod:`.accumulate`).  A log in memory is one block, and its result holds
the estimates and references; a long file whose format reads in blocks
(:func:`epslog.io.blocks.open_blocks`, Parquet from :data:`STREAM_ROWS` rows)
is validated a row group at a time, with the estimator's own stream
(:meth:`Method.open_stream <epslog.observers.methods.Method.open_stream>`),
in memory that does not grow with the log's length, and gives the same
sections and numbers to round-off, with traces decimated for the reports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import DataError
from ..log import MAX_SIGNAL, REQUIRED, Log, check_finite
from ..observers.methods import DEFAULT_METHOD, get_method
from ..observers.streams import NotStreamable
from ..params import Params, load_params
from ..quantities import BESIDE, ESTIMATED
from ..references.sensors import SensorCorrections, applied_delays, correct_log
from ..runtime.prefetch import prefetched
from .accumulate import Accumulator, BandsNeeded, Findings
from .blocks import (
    CHANNELS,
    FILTERED,
    LogBlocks,
    contexts,
    corrected_blocks,
    file_blocks,
    memory_blocks,
    with_context,
)
from .gates import Gate, evaluate_gates
from .result import ReconstructionCheck, SegmentResult, Trace, ValidationResult
from .settings import DEFAULT_TRACE_POINTS, ValidationSettings

if TYPE_CHECKING:
    from ..io import ReadOptions
    from ..references.build import References

#: Samples per block of a long file (a Parquet row group of epslog's own tables).
BLOCK = 131_072
#: Parquet logs of fewer rows (35 min at 1 kHz) are read whole, so that their result holds the estimates and
#: the references sample by sample (and its metrics are the whole-array formulas', bit for bit); the memory
#: of a longer log's whole read would grow with its length.
STREAM_ROWS = 1 << 21
#: Samples of a log read in blocks that the inputs' delays and the free fit of eqs. (13) and (1b) sum at most
#: (17 min at 1 kHz): every k-th block of a longer one, spread over it.  A sensor's delay and the plant's fit
#: are settled within minutes; summing hours of them would make ``validate`` of a long log cost more than
#: twice its estimate.
SENSOR_SAMPLES = 1 << 20


def validate_log(
    log: Log,
    params: Params | None = None,
    *,
    method: str = DEFAULT_METHOD,
    settings: ValidationSettings | None = None,
    name: str | None = None,
    block: int | None = None,
    plausibility: bool = False,
    signals: bool = False,
) -> ValidationResult:
    """Run the estimator over ``log`` and compute its error metrics against the log's references.

    Parameters
    ----------
    log : Log
        Needs the observers' channels; ``rack_force``, ``motor_velocity``
        and ``driver_torque`` add references.
    params : Params, optional
        Plant parameters, observer bounds, ``[kalman]`` noise levels; the
        built-in preset (:func:`epslog.params.load_params`) if not given, as
        for :func:`epslog.api.validate_file`.
    method : str
        The estimator (:data:`epslog.observers.methods.METHODS`).
    settings : ValidationSettings, optional
        Window, segments, tolerance bands, the differentiator of ``T_d_ref``;
        the defaults of :class:`~epslog.validation.settings.ValidationSettings` if not given.
    name : str, optional
        How the log is named in the result (its ``source`` by default).
    block : int, optional
        Feed it ``block`` samples at a time, as a long file is fed (the
        metrics to round-off, decimated traces, no estimates kept); by
        default the log is one block.
    plausibility : bool
        Also warn where the log's values look unlike what the plant makes
        of them (:mod:`epslog.references.plausible`: a motor velocity in
        rpm, a wrong ``r_m``), as :func:`validate_file` does.
    signals : bool
        Also keep the inputs and the adaptive gain over the window, decimated
        for the reports' plots (:attr:`ValidationResult.signals`).

    Returns
    -------
    ValidationResult

    Raises
    ------
    EpslogError
        Unknown method, a channel missing, non-finite reference values, a
        window or segment without samples.
    """
    get_method(method)
    params = params if params is not None else load_params()
    settings = settings if settings is not None else ValidationSettings()
    source = name or log.source
    if len(log) < 3:
        raise DataError(f"{source}: {len(log)} samples, too few to validate")
    log, corrections = correct_log(log, params, settings.sensors, name=source, window_s=settings.deriv_window,
                                   polyorder=settings.deriv_order)  # fmt: skip
    blocks = memory_blocks(log, settings, block=block, source=source)
    points = None if block is None or block >= len(log) else DEFAULT_TRACE_POINTS
    return run_validation(blocks, params, method=method, settings=settings, source=source, trace_points=points,
                          corrections=corrections, applied=applied_delays(log), plausibility=plausibility,
                          signals=signals)  # fmt: skip


def run_validation(blocks: LogBlocks, params: Params, *, method: str, settings: ValidationSettings, source: str,
                   trace_points: int | None, corrections: SensorCorrections | None = None,
                   applied: Mapping[str, float] | None = None, plausibility: bool = False,
                   signals: bool = False) -> ValidationResult:  # fmt: skip
    """The validation of a log given as blocks (:mod:`.blocks`), every section of the result.

    ``corrections``: the inputs' offsets already subtracted from the blocks;
    without, they are measured on the blocks (the torque sensor's in the
    hands-off windows) and subtracted here.  ``applied``: the delays applied
    when the log was read, by channel [s].  ``plausibility``: also issue the
    plausibility warnings of the plant (:mod:`epslog.references.plausible`),
    and, for blocks of a file (whose reader read its first block silently),
    those of the log alone (:mod:`epslog.io.plausible`), on the sample the
    channels' facts are measured on.

    Raises
    ------
    NotStreamable
        The method cannot run on these blocks (the Kalman methods on a file with gaps).
    """
    if blocks.facts.n < 3:
        raise DataError(f"{source}: {blocks.facts.n} samples, too few to validate")
    hands = _hands_off_ranges(blocks, settings, source)
    if corrections is None:
        corrections = _block_corrections(blocks, params, settings, source, hands)
        blocks = corrected_blocks(blocks, corrections)
    try:
        found, kept = _fed(blocks, params, method=method, settings=settings, source=source,
                           trace_points=trace_points, bands=None, hands=hands, signals=signals)  # fmt: skip
    except BandsNeeded as exc:  # an estimate far off left too many samples to decide: again, the bands known
        found, kept = _fed(blocks, params, method=method, settings=settings, source=source,
                           trace_points=trace_points, bands=exc.bands, hands=hands, signals=signals)  # fmt: skip
    found_windows = {c: f.window_s for c, f in kept["sample"].channels.items()
                     if f.window_s and f.angle_resolution is not None}  # fmt: skip
    delays = kept["delays"].result(step=blocks.facts.step, applied=applied, windows=found_windows)
    if plausibility:
        _plausibility(kept["sample"], params, blocks=blocks, source=source)
    return _result(found, kept, blocks, params=params, method=method, settings=settings, source=source,
                   sensors=(corrections, delays))  # fmt: skip


def _plausibility(sample, params: Params, *, blocks: LogBlocks, source: str) -> None:
    """Issue the plausibility warnings of ``sample`` (a :class:`~epslog.align.facts.LogSample` of the log)."""
    from ..io.plausible import issue, log_warnings
    from ..references.plausible import plant_warnings

    meta = sample.metadata
    found = [] if blocks.checked else log_warnings(sample.pieces, meta, source=source)
    issue(found + plant_warnings(sample.pieces, params, meta, source=source), blocks.whole)


def _filter_window(settings: ValidationSettings, step: float) -> int:
    """The samples of the Savitzky-Golay window behind ``T_d_ref`` at the sample step ``step``."""
    import numpy as np

    from ..references.savgol import window_samples

    return window_samples(np.zeros(2), settings.deriv_window, settings.deriv_order, step=step)[0]


def _hands_off_ranges(blocks: LogBlocks, settings: ValidationSettings, source: str) -> list[tuple[int, int]]:
    """The samples of the log's hands-off windows, each shortened by half a filter window (whole-log indices)."""
    from ..references.sensors import window_ranges_in_blocks

    windows = settings.sensors.for_log(source)
    if not windows:
        return []
    facts = blocks.facts
    return window_ranges_in_blocks(blocks.time_blocks, windows, window=_filter_window(settings, facts.step),
                                   name=source, t0=facts.t0, t_end=facts.t_end)  # fmt: skip


def _block_corrections(blocks: LogBlocks, params: Params, settings: ValidationSettings, source: str,
                       hands: list[tuple[int, int]]) -> SensorCorrections:  # fmt: skip
    """The corrections of a log read in blocks: the torque sensor's offset measured on excerpts of its windows."""
    from ..references.sensors import sensor_corrections, torque_offset_in_rows

    windows = settings.sensors.for_log(source)
    facts = blocks.facts
    measured = None
    if windows:
        measured = {"torsion_bar_torque": torque_offset_in_rows(
            blocks.access.rows, params, windows, hands, n=facts.n, step=facts.step, restarts=facts.restarts,
            name=source, window_s=settings.deriv_window, polyorder=settings.deriv_order)}  # fmt: skip
    return sensor_corrections(params, settings.sensors, name=source, measured=measured)


def _fed(blocks: LogBlocks, params: Params, *, method: str, settings: ValidationSettings, source: str,
         trace_points: int | None, bands, hands: list[tuple[int, int]], signals: bool = False,
         ) -> tuple[Findings, dict]:  # fmt: skip
    """The accumulator fed every block: its findings, and the first block's reference set (with a log of one
    block, its estimates too), the sums of the inputs' candidate delays and, with ``signals``, the inputs and k5
    decimated for the reports."""
    from ..align.facts import ChunkSampler, LogSample
    from ..references.sensors import DelaySums, delay_shifts, delay_substeps

    facts = blocks.facts
    whole = blocks.whole is not None
    acc = Accumulator(facts, settings, bands=bands, trace_points=trace_points, one_block=whole)
    sampler = ChunkSampler(facts.n) if not whole else None
    w = _filter_window(settings, facts.step)
    delays = DelaySums(params, shifts=delay_shifts(facts.step, w, settings.sensors.max_delay),
                       sub=delay_substeps(facts.step))  # fmt: skip
    kept: dict = {"delays": delays}
    fed = _SignalTraces(facts.window, trace_points) if signals else None
    ctx = _BlockContext(params=params, settings=settings, facts=facts, source=source, hands=hands,
                        shifts=delays.shifts, sub=delays.sub)  # fmt: skip
    stride = 1 if whole else max(1, -(-facts.n // SENSOR_SAMPLES))

    def prepared(stream):  # each block read, estimated, its references filtered (ahead of the metrics, on a long log)
        for i, (a, log, before, after) in enumerate(contexts(blocks.blocks, w)):
            local = [r - a for r in facts.restarts if a <= r < a + len(log)]
            est = stream.feed(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                              restarts=[0, *local] if a == 0 else local)  # fmt: skip
            estimates = {q: getattr(est, q) for q in ESTIMATED}
            est.check_finite(source=source, offset=a)
            yield a, log, est, estimates, _block_references(log, before, after, a, ctx, sensed=i % stride == 0)

    with get_method(method).open_stream(params, blocks.access) as stream:
        work = prepared(stream)
        for a, log, est, estimates, (refs, recon, terms, fits, ref_set, part) in (work if whole else prefetched(work)):
            acc.feed(a, log.time, estimates, refs, reconstruction=recon, residuals=terms, fits=fits)
            if fed is not None:
                fed.add(a, log, est)
            delays.merge(part)
            if sampler is not None:
                sampler.add(a, log)
            if "references" not in kept:
                kept["references"] = ref_set
                if whole:
                    kept["estimates"] = est
    kept["sample"] = LogSample.of(blocks.whole) if whole else sampler.sample()
    kept["signals"] = fed.result() if fed is not None else {}
    return acc.result(), kept


#: What the reports plot beside the estimates: the three inputs (the log's) and the adaptive gain (the estimates').
SIGNALS = (*REQUIRED, "kappa5")


class _SignalTraces:
    """The window's inputs (y1, y2, T_m) and k5, decimated min/max per bucket as the traces are, block by block."""

    def __init__(self, window, trace_points: int | None):
        from .accumulate import BucketExtremes
        from .settings import DEFAULT_TRACE_POINTS

        self.window = window
        points = trace_points if trace_points is not None else DEFAULT_TRACE_POINTS  # for plots only: never the whole
        self.buckets = BucketExtremes(max(window.n, 1), points, len(SIGNALS))
        self.has_gain = False  # the Kalman methods have no k5 (NaN throughout): it is plotted as 0 and left out

    def add(self, a: int, log, est) -> None:
        import numpy as np

        lo, hi = max(self.window.start, a) - a, min(self.window.stop, a + len(log)) - a
        if hi <= lo:
            return
        k5 = np.asarray(est.kappa5, dtype=float)[lo:hi]
        self.has_gain = self.has_gain or bool(np.isfinite(k5).any())
        self.buckets.add(log.time[lo:hi], (*(log[name][lo:hi] for name in REQUIRED), np.nan_to_num(k5, nan=0.0)))

    def result(self) -> dict:
        """By name: ``(time, values)`` of the samples kept [s, the signal's SI unit]; k5 left out where the method
        has none (NaN throughout)."""
        time, rows = self.buckets.result()
        out = {name: (time, rows[:, j]) for j, name in enumerate(SIGNALS)}
        if not self.has_gain:
            del out["kappa5"]
        return out


@dataclass(frozen=True, kw_only=True, eq=False)
class _BlockContext:
    """What every block's references need: the plant, the settings, the log's facts and hands-off windows."""

    params: Params
    settings: ValidationSettings
    facts: object
    source: str
    hands: list
    shifts: int
    sub: int


def _block_delays(x: Log, prep, lo: int, hi: int, a: int, ctx: _BlockContext):
    """The block's sums of the inputs' candidate delays (its samples ``lo:hi`` of ``x``, the first ``a`` of the log)."""
    import numpy as np

    from ..references.sensors import DelaySums, valid_shifts

    facts = ctx.facts
    part = DelaySums(ctx.params, shifts=ctx.shifts, sub=ctx.sub)
    valid = valid_shifts(hi - lo, start=a, n=facts.n, restarts=facts.restarts, shifts=ctx.shifts)
    index = np.arange(a, a + hi - lo)
    valid &= index >= facts.window.start
    hands = None
    if ctx.hands:
        hands = np.zeros(hi - lo, dtype=bool)
        for h0, h1 in ctx.hands:
            hands |= (index >= h0) & (index < h1)
    part.add(prep, lo, hi, valid, hands)
    return part


def _block_references(log: Log, before: Log | None, after: Log | None, a: int, ctx: _BlockContext, *,
                      sensed: bool = True):  # fmt: skip
    """The block's references, what makes ``T_d_ref``'s check, the residuals' two sides and regressions, the
    reference set they come from, and the sums of the inputs' candidate delays (the last two only where
    ``sensed``: see :data:`SENSOR_SAMPLES`).

    The filtered ones (``T_d_ref``, the residuals) are computed on the
    block with its context around it, so that the zero-phase filters see
    what they see on the whole log, and through one filter (each channel
    smoothed once); each reference is checked finite (its first bad row
    named).
    """
    from ..references.build import build_references, driver_torque_1a
    from ..references.residuals import equation_regressors, prepare, residual_terms

    params, settings, facts, source = ctx.params, ctx.settings, ctx.facts, ctx.source
    x, lo = with_context(log, before, after, a=a, restarts=facts.restarts, channels=FILTERED)
    hi = lo + len(log)
    filt = {"window_s": settings.deriv_window, "polyorder": settings.deriv_order, "step": facts.step}
    prep = prepare(x, source, **filt)
    t_d_ref, derivative = driver_torque_1a(x, params, **filt, smoothed={c: prep.s(c) for c in REQUIRED[:2]})
    t_d_ref = replace(t_d_ref, values=t_d_ref.values[lo:hi])
    ref_set = build_references(log, params, **filt, t_d_ref=(t_d_ref, derivative))
    refs = {}
    named = [(q, ref_set.references.get(q), q) for q in ESTIMATED] + [(n, r, BESIDE[n]) for n, r in ref_set.beside.items()]
    for name, ref, quantity in named:
        if ref is not None:
            check_finite(ref.values, source=source, channel=ref.channel or name, what="channel", offset=a,
                         limit=MAX_SIGNAL)  # fmt: skip
            refs[name] = (ref.values, ref.source, quantity)
    recon = None
    if ref_set.reconstruction is not None:  # T_d_ref, reported beside the channel, against the channel
        recon = (next(n for n, r in ref_set.beside.items() if r is ref_set.reconstruction), "driver_torque",
                 ref_set.reconstruction.source)  # fmt: skip
    terms = {eq: (lhs[lo:hi], rhs[lo:hi]) for eq, (lhs, rhs) in residual_terms(x, params, prepared=prep).items()}
    if not sensed:
        from ..references.sensors import DelaySums

        return refs, recon, terms, {}, ref_set, DelaySums(params, shifts=ctx.shifts, sub=ctx.sub)
    fits = {eq: (y[lo:hi], [c[lo:hi] for c in X]) for eq, (y, X) in equation_regressors(x, params, prepared=prep).items()}
    return refs, recon, terms, fits, ref_set, _block_delays(x, prep, lo, hi, a, ctx)


def _result(found: Findings, kept: dict, blocks: LogBlocks, *, params: Params, method: str,
            settings: ValidationSettings, source: str, sensors) -> ValidationResult:  # fmt: skip
    """The :class:`ValidationResult` of what the accumulator found (``sensors``: the corrections and delays)."""
    facts = blocks.facts
    refs: References = kept["references"]
    recon = found.reconstruction
    channels = _channel_facts(kept["sample"].channels, *sensors)
    diagnosis = _diagnosis(found, channels, params=params, settings=settings, step=facts.step, method=method)
    return ValidationResult(
        log=source, method=method, params_source=params.source, settings=settings,
        window=(facts.window.t0, facts.window.t1), quantities=found.quantities, references=dict(found.sources),
        ground_truth=tuple(q for q in found.quantities if q in refs.references and refs.references[q].truth),
        missing=dict(refs.missing),
        segments={seg.name: SegmentResult(segment=seg, window=(facts.segments[seg.name].t0, facts.segments[seg.name].t1),
                                          quantities=found.segments[seg.name]) for seg in settings.segments},
        reconstruction=None if recon is None else ReconstructionCheck(
            source=refs.reconstruction.source, metrics=recon,
            max_abs_over_peak=recon.max_abs / recon.peak if recon.peak > 0 else math.nan),
        derivative=refs.derivative, samples=facts.n, window_samples=facts.window.n,
        traces={q: Trace(time=t, estimate=e, reference=r) for q, (t, e, r) in found.traces.items()},
        signals=kept["signals"],
        estimates=kept.get("estimates"), reference_set=refs if blocks.whole is not None else None,
        residuals=found.residuals, sensors=sensors[0], delays=sensors[1], channels=channels, diagnosis=diagnosis,
        gaps=list(facts.gaps),
    )  # fmt: skip


def _channel_facts(measured: dict, corrections: SensorCorrections | None, delays: Mapping) -> dict:
    """The facts measured of each channel, with the offset subtracted from it and its estimated delay slotted in
    (its whole delay, applied and left; what was applied where the rest is within a quarter sample)."""
    offsets = corrections.offsets if corrections is not None else {}
    out = {}
    for c, f in measured.items():
        d = delays.get(c)
        delay = f.delay_s if d is None or d.delay is None else d.applied if d.on_time else d.total
        out[c] = replace(f, offset=offsets.get(c, f.offset), delay_s=delay)
    return out


def _diagnosis(found: Findings, channels: dict, *, params: Params, settings: ValidationSettings, step: float,
               method: str):  # fmt: skip
    """What the residuals, the metrics and the channels say is at fault (:mod:`.diagnosis`)."""
    from ..references.floors import quantisation_floors
    from .diagnosis import diagnose

    floors = quantisation_floors({c: f.resolution for c, f in channels.items()}, params, step=step,
                                 window_s=settings.deriv_window, polyorder=settings.deriv_order)  # fmt: skip
    return diagnose(quantities={q: m for q, m in found.quantities.items() if q in ESTIMATED}, residuals=found.residuals,
                    channels=channels, params=params, floors=floors, method=method)  # fmt: skip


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
    gates: Sequence[Gate] | None = None,
    signals: bool = False,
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
        Where to write a Rerun recording of the run, with the metrics table
        (renamed into place with the JSON: both are written, or neither).
    rrd_max_samples : int, optional
        Longest log recorded sample by sample (see :class:`epslog.outputs.rrd.RrdWriter`).
    trace_points : int, optional
        For a log validated block by block, the samples its traces keep
        (decimated as :meth:`ValidationResult.decimated` does;
        :data:`~epslog.validation.settings.DEFAULT_TRACE_POINTS` by default);
        a log read whole keeps every sample of the window.
    gates : sequence of Gate, optional
        Gates (``--fail-if``) whose outcomes the result keeps
        (:attr:`ValidationResult.gates`) and the JSON lists under ``gates``
        (:func:`~epslog.validation.gates.evaluate_gates`); the key is left
        out where none are given.
    signals : bool
        Also keep the inputs and k5 for the reports' plots (see :func:`validate_log`).
    """
    from ..io.inputs import check_command_outputs

    # a folder missing or read-only, an output over an input: said before the log is read
    check_command_outputs((json_path, rrd), logs=[path], params=params, read=read)
    get_method(method)
    params = params if isinstance(params, Params) else load_params(params)
    settings = settings if settings is not None else ValidationSettings()
    from ..io.options import with_sensor_delays
    from ..references.sensors import check_windows

    check_windows(settings.sensors, [str(path)])
    read = with_sensor_delays(read, params)  # the parameter file's delays, applied as the log is read
    result = None
    if rrd is None:  # a long log block by block, in bounded memory
        result = _validate_in_blocks(path, params, method=method, settings=settings, read=read,
                                     trace_points=DEFAULT_TRACE_POINTS if trace_points is None else trace_points,
                                     signals=signals)  # fmt: skip
    log = None
    if result is None:
        from ..io import read_log

        log = read_log(path, read)
        result = validate_log(log, params, method=method, settings=settings, name=str(path), plausibility=True,
                              signals=signals)  # fmt: skip
    if gates is not None:
        result = replace(result, gates=tuple(evaluate_gates(gates, result)))
    extra = {} if gates is None else {"gates": [g.to_dict() for g in result.gates]}
    _write_outputs(result, log, path=path, json_path=json_path, rrd=rrd, extra=extra, params=params, method=method,
                   rrd_max_samples=rrd_max_samples)  # fmt: skip
    return result


def _write_outputs(result: ValidationResult, log: Log | None, *, path, json_path, rrd, extra: dict, params: Params,
                   method: str, rrd_max_samples: int | None) -> None:  # fmt: skip
    """The JSON and the recording of :func:`validate_file`: both renamed into place together, or neither."""
    if rrd is None:
        if json_path is not None:
            result.write_json(json_path, inputs=[path], extra=extra)
        return
    from ..files import atomic_paths, write_json
    from ..outputs.rrd import write_run_rrd
    from .result import metrics_markdown

    with atomic_paths([rrd] if json_path is None else [rrd, json_path], inputs=[path]) as tmps:
        write_run_rrd(
            rrd, log=log, estimates=result.estimates, params=params, method=method, log_path=path,
            references=result.reference_set, metrics_markdown=metrics_markdown(result), max_samples=rrd_max_samples,
            into=tmps[0],
        )  # fmt: skip
        if json_path is not None:
            write_json(json_path, {**result.to_dict(), **extra}, into=tmps[1])


def _validate_in_blocks(path, params: Params, *, method: str, settings: ValidationSettings,
                        read: ReadOptions | None, trace_points: int, signals: bool) -> ValidationResult | None:  # fmt: skip
    """The validation of a long file block by block, or ``None`` where it is to be read whole."""
    from ..align.series import DEFAULT_GAP_FACTOR
    from ..io.blocks import ReadWhole, open_blocks
    from ..runtime.memory import release_freed_memory

    reader = open_blocks(path, read, min_rows=STREAM_ROWS, block=BLOCK, channels=CHANNELS)
    if reader is None:
        return None
    gap = DEFAULT_GAP_FACTOR if read is None or read.gap_factor is None else read.gap_factor
    try:  # the offsets are measured on excerpts of the hands-off windows and subtracted there (run_validation)
        blocks = file_blocks(reader, settings, gap_factor=gap, source=str(path))
        release_freed_memory()  # what the scan left scattered in the heap would add to the blocks' peak
        return run_validation(blocks, params, method=method, settings=settings, source=str(path),
                              trace_points=trace_points, plausibility=True, signals=signals)  # fmt: skip
    except (ReadWhole, NotStreamable):
        return None
