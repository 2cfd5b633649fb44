"""What a validation found: :class:`ValidationResult`, its tables, its JSON and its Markdown."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..log import gaps_line
from ..metrics.names import METRICS
from ..quantities import UNITS
from .settings import Segment, ValidationSettings

if TYPE_CHECKING:
    from ..align.facts import ChannelFacts
    from ..metrics.core import QuantityMetrics
    from ..observers.estimates import Estimates
    from ..references.build import DerivativeSettings, References
    from ..references.residuals import EquationResidual
    from ..references.sensors import DelayEstimate, SensorCorrections
    from .diagnosis import Diagnosis


def metrics_markdown(result) -> str:
    """The metrics document of a validation: Markdown tables, a row per metric and a column per quantity.

    ``result`` is a :class:`~epslog.validation.result.ValidationResult`.  The estimated quantities come in one
    table and the testbed references reported beside ground truth in a second one (four columns each: narrow
    enough for the document panel); the reference each quantity was validated against follows.
    """
    from ..metrics import METRICS
    from ..quantities import QUANTITIES, UNITS

    def cell(v) -> str:
        return "-" if v is None else f"{v:.4g}"

    lines = [f"# Metrics: method `{result.method}`", "",
             f"Window {result.window[0]:.3f} to {result.window[1]:.3f} s (first {result.skip:g} s skipped): "
             f"{result.window_samples} of the log's {result.samples} samples; {result.references_line()}."]  # fmt: skip
    estimated = [q for q in result.quantities if not QUANTITIES[q].beside]
    beside = [q for q in result.quantities if QUANTITIES[q].beside]
    for title, qs in (("", estimated), ("## Against the testbed's references", beside)):
        if not qs:
            continue
        lines += ["", title, ""] if title else [""]
        lines += ["| metric | " + " | ".join(f"{QUANTITIES[q].label} [{UNITS[q]}]" for q in qs) + " |",
                  "|---|" + "---:|" * len(qs)]  # fmt: skip
        lines += [f"| {m} | " + " | ".join(cell(result.quantities[q].value(m)) for q in qs) + " |"
                  for m in (*METRICS, "band", "peak")]  # fmt: skip
    lines += ["", "## References", ""]
    lines += [f"- **{QUANTITIES[q].label}** ({q}): {src}" for q, src in result.references.items()]
    lines += [f"- **{q}**: missing, {why}" for q, why in result.missing.items()]
    lines += ["", "nrmse = RMSE / peak-to-peak range of the reference; nrmse_peak = RMSE / max |reference|; "
              "lag_s > 0: the estimate lags behind."]  # fmt: skip
    return "\n".join(lines) + "\n"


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
        from ..outputs.decimate import decimate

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
    signals : dict of str to (ndarray, ndarray)
        The inputs ``wheel_velocity``, ``torsion_bar_torque``, ``motor_torque``
        and the adaptive gain ``kappa5`` (where the method has one) over the
        window, as plotted beside the traces: ``(time [s], values [SI])``,
        decimated min/max per bucket like them.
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
        (:func:`epslog.references.residuals.equation_residuals`): whether the parameters
        fit the log at all.
    channels : dict of str to ChannelFacts
        What was measured of each input channel (rate, jitter, quantisation
        step: :mod:`epslog.align.facts`), by canonical name.
    diagnosis : Diagnosis or None
        What the residuals, the metrics and the channels say is at fault:
        the parameters, a sensor, or the estimator
        (:mod:`epslog.validation.diagnosis`).
    sensors : SensorCorrections or None
        The offsets subtracted from the inputs and the delays applied when
        the log was read (:mod:`epslog.references.sensors`).
    delays : dict of str to DelayEstimate
        What is left of each input's delay against the others, as the
        residuals tell it.
    gates : tuple of GateResult
        The ``--fail-if`` gates checked on this result, in order
        (:func:`epslog.validation.gates.evaluate_gates`, which
        :func:`~epslog.validation.validate.validate_file` runs); empty where
        none were given.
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
    signals: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    samples: int = 0
    window_samples: int = 0
    estimates: Estimates | None = field(default=None, repr=False)
    reference_set: References | None = field(default=None, repr=False)
    residuals: dict[str, EquationResidual] = field(default_factory=dict)
    channels: dict[str, ChannelFacts] = field(default_factory=dict)
    diagnosis: Diagnosis | None = None
    sensors: SensorCorrections | None = None
    delays: dict[str, DelayEstimate] = field(default_factory=dict)
    gates: tuple = ()
    gaps: list[tuple[float, float]] = field(default_factory=list)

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

    def to_pandas(self):
        """The metrics as a ``pandas.DataFrame``: a row per span and quantity, a column per metric.

        The index is ``(span, quantity)``, the span ``"window"`` (the
        evaluation window) or a segment's name; beside the metrics of
        :data:`~epslog.metrics.names.METRICS` (and ``band``, ``peak``, ``n``)
        the columns ``unit`` and ``reference`` (where the reference comes from).
        """
        import pandas as pd

        rows, index = [], []
        spans = [("window", self.quantities), *((name, s.quantities) for name, s in self.segments.items())]
        for span, table in spans:
            for q, m in table.items():
                index.append((span, q))
                rows.append({**m.to_dict(), "unit": UNITS[q], "reference": self.references.get(q)})
        frame = pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["span", "quantity"]))
        frame.attrs["log"], frame.attrs["method"] = self.log, self.method
        return frame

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
            "gaps": [{"start": a, "end": b, "duration": b - a} for a, b in self.gaps],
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
            "channel_facts": {c: f.to_dict() for c, f in self.channels.items()},
            "diagnosis": None if self.diagnosis is None else self.diagnosis.to_dict(),
            "sensors": self.sensors_dict(),
            "definitions": {
                **METRICS,
                "window": "evaluation window [t0, t1] in the log's time [s]; starts settings.skip after the first sample",
                "window_samples": "samples in the evaluation window (samples: in the log)",
                "gaps": "steps of the log's time far longer than its sample step [s]: the estimators restart after "
                        "each, and the lag is searched with each closed to one step",
                "band": "tolerance band half-width [unit] of in_band and convergence_s",
            },
        }

    def sensors_dict(self) -> dict:
        """The JSON form of the inputs' offsets and delays: ``{"channels": {...}, "delays": {...}}``."""
        return {"channels": {} if self.sensors is None else self.sensors.to_dict(),
                "delays": {c: d.to_dict() for c, d in self.delays.items()}}  # fmt: skip

    def sensor_lines(self) -> list[str]:
        """One line per input corrected, and one per input whose delay was estimated."""
        lines = [] if self.sensors is None else self.sensors.lines()
        return lines + [d.line() for d in self.delays.values()]

    def write_json(
        self, path: str | Path, *, inputs: Iterable[str | Path] = (), extra: Mapping[str, object] | None = None
    ) -> Path:
        """Write :meth:`to_dict` (and the keys of ``extra``) as JSON to ``path``.

        Written atomically, never over one of ``inputs``.
        """
        from ..files import write_json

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

    def gaps_line(self) -> str:
        """One line on the log's gaps (empty without any): :func:`epslog.log.gaps_line`."""
        return gaps_line(self.gaps)

    def format_table(self) -> str:
        """A readable text table: one column per quantity, one row per metric."""
        lines = [
            f"{self.log}: method {self.method}, window {self.window[0]:.3f} to {self.window[1]:.3f} s "
            f"(first {self.skip:g} s skipped): {self.window_samples} of the log's {self.samples} samples"
        ]
        lines.append("  " + self.references_line())
        if self.gaps:
            lines.append("  " + self.gaps_line())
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
        lines.extend(self._residual_lines())
        if self.channels:
            lines.append("channels (rate and jitter of each one's own samples, quantisation step of its values):")
            width = max(len(c) for c in self.channels)
            lines.extend(f"  {c + ':':<{width + 1}}  {f.describe()}" for c, f in self.channels.items())
        sensor_lines = self.sensor_lines()
        if sensor_lines:
            lines.append("sensors:")
            lines.extend(f"  {line}" for line in sensor_lines)
        if self.diagnosis is not None and self.diagnosis.message:
            lines.append(f"verdict: {self.diagnosis.message}")
        lines.append(
            "nrmse = RMSE / peak-to-peak range of the reference; nrmse_peak = RMSE / max |reference|; "
            "lag_s > 0: the estimate lags behind;"
        )
        lines.append(
            "convergence_s: time from the first sample until |error| first stays inside the band for 1 s "
            "(- if never); in_band: share of samples inside it; estimate ~ gain * reference + offset."
        )
        return "\n".join(lines)


    def _residual_lines(self) -> list[str]:
        """A line per residual of eqs. (13) and (1b), with what the diagnosis makes of it."""
        from ..references.residuals import RESIDUAL_LIMITS

        lines = []
        for eq, r in self.residuals.items():
            finding = self.diagnosis.equations.get(eq) if self.diagnosis is not None else None
            if finding is not None:
                note = finding.note()
            else:
                note = ": the parameters do not fit this log" if r.relative > RESIDUAL_LIMITS[eq] else ""
            lines.append(f"  residual of eq. ({eq}) with these parameters: RMS {r.rms:.4g} {r.unit} = "
                         f"{100 * r.relative:.2f} % of its terms (offset {r.offset:.4g} {r.unit}){note}")  # fmt: skip
        return lines


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def format_value(v: float | int | None) -> str:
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
        rows.append((metric, *(format_value(getattr(m, metric)) for m in quantities.values())))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
            for r in rows]  # fmt: skip
