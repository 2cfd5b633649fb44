"""Rerun recordings (``.rrd``) of a run: measured channels, estimates, references, errors.

Layout of a recording (one entity per quantity, its series side by side in
one multi-scalar column so that the estimate and its references share one
time column, and its error in an entity of its own):

=========================  ===================================================
entity                     series (names carry the unit), drawn in this order
=========================  ===================================================
``/driver_torque``         T_d_ref (eq. 1a), T_d truth, T_d_hat
``/rack_force``            F sensor, F truth, F_hat
``/shaft_velocity``        omega_t = motor/r_m, omega_t truth, omega_t_hat
``/error/driver_torque``   T_d_hat minus the metrics' reference (the truth where the log has it)
``/error/...``             likewise for the rack force and the shaft velocity
``/adaptive_gain``         k5
``/measured``              y1 wheel velocity, y2 torsion bar torque, T_m motor torque
``/info/...``              static markdown documents: run, parameters, metrics
=========================  ===================================================

Series absent from a log are left out.  Colours are fixed by role:
estimate blue, reference orange, truth green, error red; the estimate is
drawn last (on top) and thinnest, the reference widest, so that all three
stay visible where they agree.  The default blueprint gives each quantity
a row: its signals, and beside them its error on its own y axis.  The one
timeline, ``time``, is the time since the log's first sample as an integer
number of nanoseconds (a float seconds column would be rounded by rerun).

A log longer than ``max_samples`` (:data:`DEFAULT_MAX_SAMPLES`) samples is
recorded as an overview: each entity keeps, in each of a fixed number of
buckets, the samples where each of its series has its minimum and its
maximum (:mod:`epslog.outputs.decimate`), so that every peak is there; the
run document and a warning say so, with the bucket's length.
"""

from __future__ import annotations

import math
import os
import threading
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import OptionError, OutputError
from ..files import atomic_path
from ..observers.methods import get_method

if TYPE_CHECKING:
    from ..log import Log
    from ..observers.estimates import Estimates
    from ..params import Params
    from ..references import References

#: Fixed colours (RGBA) by role of a series.
COLORS = {
    "estimate": 0x1F77B4FF,  # blue
    "reference": 0xFF7F0EFF,  # orange
    "truth": 0x2CA02CFF,  # green
    "error": 0xD62728FF,  # red
    "gain": 0x9467BDFF,  # purple
}
MEASURED_COLORS = (0x7F7F7FFF, 0x8C564BFF, 0x17BECFFF)
#: Line widths [ui points] by role: the estimate, drawn on top, thinnest.
WIDTHS = {"reference": 5.0, "truth": 3.0, "estimate": 1.25, "error": 1.25, "gain": 1.25, "measured": 1.25}
#: Longest log recorded sample by sample; a longer one is recorded as a min/max-per-bucket overview.
DEFAULT_MAX_SAMPLES = 4_000_000
#: How long the end of a recording may go without its file growing [s]: rerun's file writer that failed to
#: write (a full disk) either says so or, at times, leaves the flush waiting for ever; one still writing the
#: last chunks grows the file every fraction of a second.
FLUSH_STALL_S = 10.0
#: Series of the widest entity: the overview's buckets are sized so that it keeps at most max_samples rows.
WIDEST = 3
#: Rows per ``send_columns`` call.
SLICE_ROWS = 100_000
TIMELINE = "time"


def held_until_exit(obj) -> None:
    """Keep ``obj`` referenced, its finaliser never run, until the process ends: a daemon thread waits for ever
    with it (the interpreter stops such threads at exit without freeing what their frames hold)."""
    threading.Thread(target=_hold, args=(obj, threading.Event()), daemon=True, name="epslog-held-recording").start()


def _hold(obj, never: threading.Event) -> None:
    never.wait()


@dataclass(frozen=True, kw_only=True)
class Series:
    """One time series of a recording.

    Attributes
    ----------
    name : str
        Display name with its unit, e.g. ``"F_hat [N]"``.
    role : str
        ``estimate``, ``reference``, ``truth``, ``error``, ``gain`` or ``measured``.
    values : ndarray, shape (n,)
        One value per sample of the recording's time base.
    """

    name: str
    role: str
    values: np.ndarray


@dataclass(frozen=True, kw_only=True)
class Group:
    """The series of one entity (one quantity)."""

    path: str
    title: str
    series: tuple[Series, ...]


@dataclass(frozen=True, kw_only=True)
class Recording:
    """Everything a ``.rrd`` file will hold.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s].
    groups : sequence of Group
        The time series, by entity.
    documents : mapping of str to str
        Static markdown documents by entity path (``/info/parameters``...).
    recording_id : str
        Stable id: the viewer replaces a recording with the same id.
    panels : sequence of str
        Entity paths that get a time-series panel in the default blueprint,
        top to bottom.
    ranges : mapping of str to (float, float)
        The y range a panel opens on, where autoscaling would mislead (see
        :func:`axis_ranges`).
    """

    time: np.ndarray
    groups: tuple[Group, ...]
    documents: Mapping[str, str] = field(default_factory=dict)
    recording_id: str = ""
    panels: tuple[str, ...] = ()
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)


def recording_id_for(log_path: str | Path) -> str:
    """A recording id derived from the log's absolute path (stable across runs)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "epslog:" + str(Path(log_path).resolve())))


def time_ns(time: np.ndarray) -> np.ndarray:
    """Time since the first sample as int64 nanoseconds, rounded to the nearest."""
    t = np.asarray(time, dtype=np.float64)
    return np.round((t - t[0]) * 1e9).astype(np.int64)


#: Log channels that hold ground truth (simulation), by quantity.
TRUTH_CHANNELS = {"driver_torque": "driver_torque", "shaft_velocity": "shaft_velocity", "rack_force": "rack_force_true"}


def quantity_groups(log: Log, estimates: Estimates, references: References) -> list[Group]:
    """The driver torque, rack force and shaft velocity entities, and their errors (see :func:`build_recording`)."""
    quantities = (
        ("driver_torque", "Driver torque", "T_d", "Nm", estimates.driver_torque, "driver_torque_1a", "T_d_ref (1a)"),
        ("rack_force", "Rack force", "F", "N", estimates.rack_force, "rack_force_sensor", "F sensor"),
        ("shaft_velocity", "Shaft velocity", "omega_t", "rad/s", estimates.shaft_velocity, "shaft_velocity_motor",
         "omega_t = motor/r_m"),
    )  # fmt: skip
    groups, errors = [], []
    for key, title, symbol, unit, est, beside_name, testbed_label in quantities:
        series = []
        ref = references.references.get(key)
        truth_channel = TRUTH_CHANNELS[key]
        # the testbed's reference: the metric's own, or the one reported beside the ground truth
        testbed = references.beside.get(beside_name) if ref is not None and ref.channel == truth_channel else ref
        if testbed is not None:
            series.append(Series(name=f"{testbed_label} [{unit}]", role="reference", values=testbed.values))
        if truth_channel in log:
            series.append(Series(name=f"{symbol} truth [{unit}]", role="truth", values=log[truth_channel]))
        series.append(Series(name=f"{symbol}_hat [{unit}]", role="estimate", values=est))  # last: on top
        groups.append(Group(path=f"/{key}", title=f"{title} [{unit}]", series=tuple(series)))
        if ref is not None:
            against = f"{symbol} truth" if ref.truth else testbed_label
            errors.append(Group(path=f"/error/{key}", title=f"{title} error [{unit}]", series=(
                Series(name=f"{symbol}_hat - {against} [{unit}]", role="error", values=est - ref.values),)))  # fmt: skip
    return groups + errors


#: The start-up transient the error panels' range leaves out [s], as validate's default --skip does.
RANGE_SKIP_S = 1.0


def axis_ranges(estimates: Estimates, groups: Sequence[Group] = (), time: np.ndarray | None = None,
                ) -> dict[str, tuple[float, float]]:  # fmt: skip
    """The y ranges panels open on, where autoscaling misleads.

    The adaptive gain k5 from 0 to a tenth above its largest value: it stays
    near its lower bound most of the time, and autoscaled, a drift of a
    thousandth of it fills the panel and reads as activity.  Each error
    panel of ``groups`` symmetric about 0, a fifth beyond its largest
    error after the first :data:`RANGE_SKIP_S` of ``time`` [s]: autoscaled,
    the observers' start-up transient (many times the error after it) leaves
    the rest a flat line between two ticks.  The viewer zooms out from there.
    """
    out: dict[str, tuple[float, float]] = {}
    if get_method(estimates.method).has_adaptive_gain:
        k5 = np.asarray(estimates.kappa5, dtype=np.float64)
        finite = k5[np.isfinite(k5)]
        if finite.size and finite.max() > 0:
            out["/adaptive_gain"] = (0.0, float(1.1 * finite.max()))
    after = slice(None) if time is None or not len(time) else slice(int(np.searchsorted(time, time[0] + RANGE_SKIP_S)), None)
    for g in groups:
        if g.path.startswith("/error/") and g.series:
            e = np.abs(np.asarray(g.series[0].values, dtype=np.float64)[after])
            e = e[np.isfinite(e)]
            if e.size and e.max() > 0:
                bound = tick_bound(float(e.max()))
                out[g.path] = (-bound, bound)
    return out


def tick_bound(largest: float) -> float:
    """The half range, 1 or 2 times a power of ten and at least a tenth above ``largest`` (> 0), that an
    error panel opens on.

    The viewer labels a y axis only at multiples of a power of ten that lie
    some 40 pixels apart or more.  A panel of the layout is under 200
    pixels high: at +-54 N it would label only the 0 (tens too dense,
    hundreds outside), at +-100 N it labels +-100 and 0, and at +-0.2 Nm
    every tenth.  The errors fill a fifth of the panel or more.
    """
    target = 1.1 * largest
    power = 10.0 ** math.floor(math.log10(target))
    return next(f * power for f in (1.0, 2.0, 10.0) if f * power >= target)  # power <= target < 10 power


def gain_group(estimates: Estimates) -> Group | None:
    """The adaptive gain k5, or ``None`` for a method that has none (the Kalman methods)."""
    if not get_method(estimates.method).has_adaptive_gain:
        return None
    return Group(path="/adaptive_gain", title=GAIN_TITLE,
                 series=(Series(name="k5 [rad^(1/2)/s^(3/2)]", role="gain", values=estimates.kappa5),))  # fmt: skip


def measured_group(log: Log) -> Group:
    """The three measured channels the observers run on."""
    measured = tuple(
        Series(name=label, role="measured", values=log[name])
        for name, label in (
            ("wheel_velocity", "y1 wheel velocity [rad/s]"),
            ("torsion_bar_torque", "y2 torsion bar torque [Nm]"),
            ("motor_torque", "T_m motor torque [Nm]"),
        )
    )
    return Group(path="/measured", title="Measured", series=measured)


def run_documents(*, log: Log, params: Params, method: str, log_path: str | Path, references: References,
                  metrics_markdown: str | None = None) -> dict[str, str]:  # fmt: skip
    """The static documents: the run, the parameters, and the metrics where given."""
    refs_text = "".join(f"- {q}: {r.source}\n" for q, r in references.references.items())
    refs_text += "".join(f"- {q}: missing ({why})\n" for q, why in references.missing.items())
    run_doc = (
        f"# epslog run\n\n- log: `{log_path}`\n- method: `{method}`\n- samples: {len(log)}\n"
        f"- span: {log.time[0]:.6f} s to {log.time[-1]:.6f} s\n- parameters: {params.source}\n"
        f"\n## References (the error is estimate minus these)\n\n{refs_text}"
    )
    documents = {
        "/info/run": run_doc,
        "/info/parameters": "# Parameters\n\n```toml\n" + params.to_toml() + "```\n",
    }
    if metrics_markdown is not None:
        documents["/info/metrics"] = metrics_markdown
    return documents


def panels_for(method: str, channels=None) -> tuple[str, ...]:
    """The time-series panels of the default blueprint (the adaptive gain for the methods that have one).

    Each quantity's panel is followed by its error's (``/error/...``), which the blueprint puts beside it;
    with the log's ``channels`` (names), only where the log gives the quantity a reference, so that no
    panel stays empty.
    """
    from ..references.build import has_reference

    gain = ("/adaptive_gain",) if get_method(method).has_adaptive_gain else ()
    out = []
    for q in ("driver_torque", "rack_force", "shaft_velocity"):
        out.append(f"/{q}")
        if channels is None or has_reference(channels, q):
            out.append(f"/error/{q}")
    return (*out, *gain)


def build_recording(
    *,
    log: Log,
    estimates: Estimates,
    params: Params,
    method: str,
    log_path: str | Path,
    references: References,
    metrics_markdown: str | None = None,
) -> Recording:
    """Assemble the recording of one run.

    Parameters
    ----------
    log : Log
        The log the estimates come from.
    estimates : Estimates
        The observer outputs on ``log``'s time base.
    params : Params
        The parameters used (stored as a document).
    method : str
        The discretization used.
    log_path : str or Path
        The log's path (stored, and the source of the recording id).
    references : References
        From :func:`epslog.references.build_references`: the reference of each
        quantity (the error series is the estimate minus it, as in the
        metrics), and the testbed references reported beside ground truth.
        The testbed reference (eq. (1a), force sensor, motor velocity) is
        drawn in the reference colour, a ground-truth channel of the log in
        the truth colour.
    metrics_markdown : str, optional
        The metrics table, as a document.
    """
    gain = gain_group(estimates)
    groups = [*quantity_groups(log, estimates, references), *([gain] if gain else []), measured_group(log)]
    return Recording(
        time=log.time,
        groups=tuple(groups),
        documents=run_documents(log=log, params=params, method=method, log_path=log_path, references=references,
                                metrics_markdown=metrics_markdown),  # fmt: skip
        recording_id=recording_id_for(log_path),
        panels=panels_for(method, log.channels),
        ranges=axis_ranges(estimates, groups, log.time),
    )


#: The colours of each quantity's panel, in its title: the legend's place would cover the traces.
_KEY = " (blue estimate, orange testbed reference, green truth)"
PANEL_TITLES = {
    "/driver_torque": "Driver torque [Nm]" + _KEY,
    "/rack_force": "Rack force [N]" + _KEY,
    "/shaft_velocity": "Shaft velocity [rad/s]" + _KEY,
    "/error/driver_torque": "T_d error [Nm]",
    "/error/rack_force": "F error [N]",
    "/error/shaft_velocity": "omega_t error [rad/s]",
    "/adaptive_gain": "Adaptive gain k5",
}
GAIN_TITLE = PANEL_TITLES["/adaptive_gain"]


def blueprint(panels: Sequence[str], documents: Sequence[str], ranges: Mapping[str, tuple[float, float]] | None = None):
    """Default layout: a row per quantity (its signals, its error beside them), a linked time axis; the documents.

    No legend covers a trace: each series is named in its tooltip, and a quantity's colours in its panel's
    title.  ``ranges`` gives the y range a panel opens on (:func:`axis_ranges`).
    """
    import rerun.blueprint as rrb

    axis = rrb.archetypes.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    ranges = ranges or {}

    def view(p):
        y = rrb.ScalarAxis(range=ranges[p]) if p in ranges else None
        return rrb.TimeSeriesView(origin=p, name=PANEL_TITLES.get(p, p), axis_x=axis, axis_y=y,
                                  plot_legend=rrb.PlotLegend(visible=False))  # fmt: skip

    rows = []
    for p in panels:
        if p.startswith("/error/"):
            continue
        error = f"/error{p}"
        rows.append(rrb.Horizontal(view(p), view(error), column_shares=[3, 2]) if error in panels else view(p))
    docs = [rrb.TextDocumentView(origin=p, name=p.rsplit("/", 1)[-1]) for p in documents]
    doc_first = sorted(docs, key=lambda v: 0 if "metrics" in str(v.origin) else 1)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*rows), rrb.Tabs(*doc_first), column_shares=[2, 1]),
        collapse_panels=True,
    )


class RrdWriter:
    """A ``.rrd`` file written as its parts become ready; atomic (temporary file, then rename).

    Rerun encodes and writes in background threads, so what is sent early is
    encoded while the caller computes the rest.  Every call to rerun is
    strict: a rejected component raises instead of being dropped.

    Parameters
    ----------
    path : str or Path
        The ``.rrd`` to write.
    time : ndarray, shape (n,)
        The sample times [s] every group is sent on.
    recording_id : str
        See :func:`recording_id_for`.
    panels, documents : sequence of str
        Entity paths of the default blueprint's time-series panels and documents.
    ranges : mapping of str to (float, float), optional
        The y range a panel opens on (:func:`axis_ranges`).
    inputs : iterable of paths
        Files the output must not overwrite.
    max_samples : int
        Longest log recorded sample by sample; a longer one is recorded as
        a min/max-per-bucket overview of at most this many rows an entity
        (:attr:`overview`), with an :class:`~epslog.errors.EpslogWarning`.
    into : path, optional
        A temporary file to write instead, which the caller renames to
        ``path`` with its other outputs (:func:`epslog.files.atomic_paths`):
        every output of a command is written, or none.  Without it the
        recording is written to ``path`` atomically on its own.

    Raises
    ------
    OutputError
        The recording cannot be written (a full disk: found when it is
        flushed, at the end of the block, within :data:`FLUSH_STALL_S`).
    """

    def __init__(self, path, *, time, recording_id: str, panels, documents, inputs=(),
                 max_samples: int = DEFAULT_MAX_SAMPLES, into: str | Path | None = None,
                 ranges: Mapping[str, tuple[float, float]] | None = None):  # fmt: skip
        path = Path(path)
        if path.suffix.lower() != ".rrd":
            raise OptionError(f"{path}: a Rerun recording must end in .rrd")
        if not (isinstance(max_samples, int) and max_samples >= 100):
            raise OptionError(f"--rrd-max-samples must be at least 100, got {max_samples}")
        self.path = path
        self._time = np.asarray(time, dtype=np.float64)
        self.overview = overview_plan(self._time, max_samples)
        if self.overview is not None:
            import warnings

            from ..errors import EpslogWarning

            warnings.warn(EpslogWarning(f"{path}: {self.overview.text(max_samples)}"), stacklevel=2)
        self._ns = time_ns(time).astype("timedelta64[ns]")
        self._id = recording_id
        self._blueprint = (tuple(panels), tuple(documents), dict(ranges or {}))
        self._atomic = atomic_path(path, inputs=inputs, into=into)
        self._rec = None

    def __enter__(self) -> RrdWriter:
        import rerun as rr

        tmp = self._tmp = self._atomic.__enter__()
        try:
            # Our chunks are already 100k rows each: the batcher would only re-buffer them.
            self._rec = rr.RecordingStream("epslog", recording_id=self._id or None, send_properties=True,
                                           batcher_config=rr.ChunkBatcherConfig.NEVER())  # fmt: skip
            self._rec.save(tmp, default_blueprint=blueprint(*self._blueprint))
        except BaseException as exc:
            self._close()
            self._atomic.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def send(self, group: Group) -> None:
        """Send one entity's time series (its min/max-per-bucket overview, for a log longer than ``max_samples``)."""
        import rerun as rr

        if self.overview is not None:
            group, ns = self.overview.reduce(group, self._time, self._ns)
        else:
            ns = self._ns
        _send_group(rr, self._rec, group, ns, ns.shape[0])

    def document(self, entity: str, text: str) -> None:
        """Log a static markdown document (the run's says whether the series are an overview)."""
        import rerun as rr

        if entity == "/info/run" and self.overview is not None:
            text += f"\n## Resolution\n\n{self.overview.text(None)}\n"
        self._rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=True, strict=True)

    def _close(self) -> None:
        if self._rec is not None:
            self._rec.disconnect()
            self._rec = None

    def _flush(self) -> None:
        """Wait for the recording to reach its file; ``RuntimeError`` once it stops growing for :data:`FLUSH_STALL_S`."""
        step, size, stalled = 0.5, -1, 0.0
        while True:
            try:
                self._rec.flush(timeout_sec=step)
                return
            except RuntimeError as exc:
                if "timed out" not in str(exc).lower():
                    raise
            now = os.path.getsize(self._tmp) if os.path.exists(self._tmp) else 0
            stalled = stalled + step if now == size else 0.0
            size = now
            if stalled >= FLUSH_STALL_S:
                raise RuntimeError(f"the file stopped growing at {size} bytes")

    def __exit__(self, kind, exc, tb):
        try:
            if kind is None:
                self._flush()
        except RuntimeError as failed:  # the file writer stopped: a full disk, a file system gone
            # rerun waits for ever to disconnect from a file writer that stopped, so the recording is left open
            held_until_exit(self._rec)
            self._rec = None
            error = OutputError(f"{self.path}: cannot write the recording ({failed}; is the disk full?)")
            self._atomic.__exit__(OutputError, error, None)
            raise error from None
        finally:
            self._close()
        return self._atomic.__exit__(kind, exc, tb)


@dataclass(frozen=True, kw_only=True)
class Overview:
    """How a log longer than ``max_samples`` is recorded: each series' min and max per bucket.

    Attributes
    ----------
    samples : int
        Samples in the log.
    buckets : int
        Buckets asked for (the same for every entity; the last may be shorter, and one fewer may do).
    bucket : int
        Samples per bucket, ``ceil(samples / buckets)``.
    seconds : float
        A bucket's length at the log's mean sample step [s].
    """

    samples: int
    buckets: int
    bucket: int
    seconds: float

    def text(self, max_samples: int | None) -> str:
        """One sentence for the user."""
        limit = f", more than --rrd-max-samples {max_samples}" if max_samples is not None else ""
        return (f"{self.samples} samples{limit}: the recording holds an overview, not every sample: of each "
                f"bucket of {self.bucket} samples ({self.seconds:.3g} s) the samples where each series has "
                f"its minimum and its maximum, so every peak is kept ({-(-self.samples // self.bucket)} "
                f"buckets)")  # fmt: skip

    def reduce(self, group: Group, time: np.ndarray, ns: np.ndarray) -> tuple[Group, np.ndarray]:
        """``group`` at the samples its overview keeps, and their times [ns]."""
        from .decimate import MinMaxBuckets

        acc = MinMaxBuckets(self.samples, buckets=self.buckets, width=len(group.series))
        for a in range(0, self.samples, 1 << 20):
            b = min(a + (1 << 20), self.samples)
            acc.add_columns(a, time[a:b], [s.values[a:b] for s in group.series])
        kept = acc.result()
        series = tuple(Series(name=s.name, role=s.role, values=kept.values[:, j]) for j, s in enumerate(group.series))
        return Group(path=group.path, title=group.title, series=series), ns[kept.index]


def overview_plan(time: np.ndarray, max_samples: int) -> Overview | None:
    """The overview of a log of ``time`` (n,) longer than ``max_samples``, else ``None`` (every sample)."""
    from .decimate import buckets_for

    n = int(time.size)
    if n <= max_samples:
        return None
    buckets = buckets_for(max_samples, WIDEST)
    bucket = -(-n // buckets)
    step = float(time[-1] - time[0]) / (n - 1)
    return Overview(samples=n, buckets=buckets, bucket=bucket, seconds=bucket * step)


def write_rrd(path: str | Path, recording: Recording, *, inputs: Iterable[str | Path] = (),
              max_samples: int = DEFAULT_MAX_SAMPLES, into: str | Path | None = None) -> Path:  # fmt: skip
    """Write ``recording`` to ``path`` atomically, with its default blueprint (see :class:`RrdWriter`).

    ``into``: a temporary file the caller renames to ``path`` together with
    its other outputs (:func:`epslog.files.atomic_paths`): the recording is
    written there.
    """
    with RrdWriter(path, time=recording.time, recording_id=recording.recording_id, panels=recording.panels,
                   ranges=recording.ranges,
                   documents=tuple(recording.documents), inputs=inputs, max_samples=max_samples,
                   into=into) as writer:  # fmt: skip
        for group in recording.groups:
            writer.send(group)
        for entity, text in recording.documents.items():
            writer.document(entity, text)
    return writer.path


def preload(panels: Sequence[str] = tuple(PANEL_TITLES), documents: Sequence[str] = ("/info/run",)):
    """Import rerun and build a blueprint once, in a background thread; returns the thread.

    Importing rerun and building the first blueprint (whose classes rerun
    creates on first use) take about a second; started before a log is
    read, most of it overlaps with the reading and the observers.  Joining
    the thread is optional: the writer works without it.
    """
    import threading

    def load():
        blueprint(panels, documents)

    thread = threading.Thread(target=load, name="epslog-preload-rerun", daemon=True)
    thread.start()
    return thread


def _send_group(rr, rec, group: Group, ns: np.ndarray, n: int) -> None:
    colors, k = [], 0
    for s in group.series:
        if s.role == "measured":
            colors.append(MEASURED_COLORS[k % len(MEASURED_COLORS)])
            k += 1
        else:
            colors.append(COLORS[s.role])
    widths = np.array([WIDTHS[s.role] for s in group.series], dtype=np.float32)
    rec.log(
        group.path,
        rr.SeriesLines(colors=np.array(colors, dtype=np.uint32), names=[s.name for s in group.series], widths=widths),
        static=True,
        strict=True,
    )
    width = len(group.series)
    # The descriptor of Scalars:scalars, and each slice's column built straight
    # from the values and precomputed offsets: rr.Scalars.columns(...).partition()
    # costs five times as much per slice.
    (template,) = rr.Scalars.columns(scalars=np.zeros(1))
    for a in range(0, n, SLICE_ROWS):
        b = min(a + SLICE_ROWS, n)
        # the series interleaved row by row, one slice at a time (it stays in cache)
        values = np.empty((b - a, width), dtype=np.float64)
        for j, s in enumerate(group.series):
            values[:, j] = s.values[a:b]
        column = rr.ComponentColumn(
            template.descriptor,
            rr.components.ScalarBatch(values.ravel()),
            offsets=np.arange(0, (b - a) * width + 1, width, dtype=np.int32),
        )
        rec.send_columns(
            group.path,
            indexes=[rr.TimeColumn(TIMELINE, duration=ns[a:b])],
            columns=[column],
            strict=True,
        )


def read_rrd_series(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read back the time series of an epslog ``.rrd``: entity -> (time ns, values (n, width)).

    For tests and for users who want the numbers out of a recording.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    parts: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static or TIMELINE not in chunk.timeline_names:
            continue
        rb = chunk.to_record_batch()
        t = rb.column(TIMELINE).cast(pa.int64()).to_numpy()
        col = rb.column("Scalars:scalars")
        flat = col.flatten().to_numpy(zero_copy_only=False)
        parts.setdefault(chunk.entity_path, []).append((t, flat.reshape(len(t), -1)))
    out = {}
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        out[entity] = (t[order], v[order])
    return out


def write_run_rrd(path, *, log, estimates, params, method, log_path, references=None, metrics_markdown=None,
                  max_samples=None, into=None):  # fmt: skip
    """Write the Rerun recording of one run (see :func:`epslog.outputs.rrd.build_recording`).

    ``references`` defaults to :func:`epslog.references.build_references` of the log; ``max_samples``
    to :data:`epslog.outputs.rrd.DEFAULT_MAX_SAMPLES`.
    """
    from ..outputs.rrd import DEFAULT_MAX_SAMPLES, build_recording, write_rrd

    if references is None:
        from ..references import build_references

        references = build_references(log, params)
    recording = build_recording(
        log=log,
        estimates=estimates,
        params=params,
        method=method,
        log_path=log_path,
        references=references,
        metrics_markdown=metrics_markdown,
    )
    return write_rrd(path, recording, inputs=[log_path], max_samples=max_samples or DEFAULT_MAX_SAMPLES, into=into)
