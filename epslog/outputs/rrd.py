"""Rerun recordings (``.rrd``) of a run: measured channels, estimates, references, errors.

Layout of a recording (one entity per quantity, its series side by side in
one multi-scalar column so that the estimate, its reference and its error sit
together and share one time column):

==================  ===================================================
entity              series (names carry the unit)
==================  ===================================================
``/driver_torque``  T_d_hat, T_d_ref (eq. 1a), T_d truth, error
``/rack_force``     F_hat, F sensor, F truth, error
``/shaft_velocity`` omega_t_hat, omega_t = motor/r_m, omega_t truth, error
``/adaptive_gain``  k5
``/measured``       y1 wheel velocity, y2 torsion bar torque, T_m motor torque
``/info/...``       static text documents: parameters, run, metrics
==================  ===================================================

Series absent from a log are left out.  Colours are fixed by role:
estimate blue, reference orange, truth green, error red.  The one timeline,
``time``, is the time since the log's first sample as an integer number of
nanoseconds (a float seconds column would be rounded by rerun).
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OutputError
from .files import atomic_path

#: Fixed colours (RGBA) by role of a series.
COLORS = {
    "estimate": 0x1F77B4FF,  # blue
    "reference": 0xFF7F0EFF,  # orange
    "truth": 0x2CA02CFF,  # green
    "error": 0xD62728FF,  # red
    "gain": 0x9467BDFF,  # purple
}
MEASURED_COLORS = (0x7F7F7FFF, 0x8C564BFF, 0x17BECFFF)
#: Rows per ``send_columns`` call.
SLICE_ROWS = 100_000
TIMELINE = "time"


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
    """

    time: np.ndarray
    groups: tuple[Group, ...]
    documents: Mapping[str, str] = field(default_factory=dict)
    recording_id: str = ""
    panels: tuple[str, ...] = ()


def recording_id_for(log_path: str | Path) -> str:
    """A recording id derived from the log's absolute path (stable across runs)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "epslog:" + str(Path(log_path).resolve())))


def time_ns(time: np.ndarray) -> np.ndarray:
    """Time since the first sample as int64 nanoseconds, rounded to the nearest."""
    t = np.asarray(time, dtype=np.float64)
    return np.round((t - t[0]) * 1e9).astype(np.int64)


#: Log channels that hold ground truth (simulation), by quantity.
TRUTH_CHANNELS = {"driver_torque": "driver_torque", "shaft_velocity": "shaft_velocity", "rack_force": "rack_force_true"}


def build_recording(
    *,
    log,
    estimates,
    params,
    method: str,
    log_path: str | Path,
    references,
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
    quantities = (
        ("driver_torque", "Driver torque", "T_d", "Nm", estimates.driver_torque, "driver_torque_1a", "T_d_ref (1a)"),
        ("rack_force", "Rack force", "F", "N", estimates.rack_force, "rack_force_sensor", "F sensor"),
        ("shaft_velocity", "Shaft velocity", "omega_t", "rad/s", estimates.shaft_velocity, "shaft_velocity_motor",
         "omega_t = motor/r_m"),
    )  # fmt: skip
    groups = []
    for key, title, symbol, unit, est, beside_name, testbed_label in quantities:
        series = [Series(name=f"{symbol}_hat [{unit}]", role="estimate", values=est)]
        ref = references.references.get(key)
        truth_channel = TRUTH_CHANNELS[key]
        # the testbed's reference: the metric's own, or the one reported beside the ground truth
        testbed = references.beside.get(beside_name) if ref is not None and ref.channel == truth_channel else ref
        if testbed is not None:
            series.append(Series(name=f"{testbed_label} [{unit}]", role="reference", values=testbed.values))
        if truth_channel in log:
            series.append(Series(name=f"{symbol} truth [{unit}]", role="truth", values=log[truth_channel]))
        if ref is not None:
            series.append(Series(name=f"error [{unit}]", role="error", values=est - ref.values))
        groups.append(Group(path=f"/{key}", title=f"{title} [{unit}]", series=tuple(series)))
    has_gain = not np.all(np.isnan(estimates.kappa5))  # the Kalman methods have no adaptive gain
    if has_gain:
        groups.append(
            Group(
                path="/adaptive_gain",
                title="Adaptive gain k5",
                series=(Series(name="k5 [rad^(1/2)/s^(3/2)]", role="gain", values=estimates.kappa5),),
            )
        )
    measured = tuple(
        Series(name=label, role="measured", values=log[name])
        for name, label in (
            ("wheel_velocity", "y1 wheel velocity [rad/s]"),
            ("torsion_bar_torque", "y2 torsion bar torque [Nm]"),
            ("motor_torque", "T_m motor torque [Nm]"),
        )
    )
    groups.append(Group(path="/measured", title="Measured", series=measured))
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
    return Recording(
        time=log.time,
        groups=tuple(groups),
        documents=documents,
        recording_id=recording_id_for(log_path),
        panels=("/driver_torque", "/rack_force", "/shaft_velocity", *(("/adaptive_gain",) if has_gain else ())),
    )


def blueprint(recording: Recording):
    """Default layout: stacked time-series panels with a linked time axis, then the documents."""
    import rerun.blueprint as rrb

    axis = rrb.archetypes.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    titles = {g.path: g.title for g in recording.groups}
    views = [rrb.TimeSeriesView(origin=p, name=titles.get(p, p), axis_x=axis) for p in recording.panels]
    docs = [rrb.TextDocumentView(origin=p, name=p.rsplit("/", 1)[-1]) for p in recording.documents]
    doc_first = sorted(docs, key=lambda v: 0 if "metrics" in str(v.origin) else 1)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*views), rrb.Tabs(*doc_first), column_shares=[3, 1]),
        collapse_panels=True,
    )


def write_rrd(path: str | Path, recording: Recording, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``recording`` to ``path`` atomically, with its default blueprint.

    Every call to rerun is strict: a rejected component raises instead of
    being dropped with a warning.
    """
    import rerun as rr

    path = Path(path)
    if path.suffix.lower() != ".rrd":
        raise OutputError(f"{path}: a Rerun recording must end in .rrd")
    ns = time_ns(recording.time).astype("timedelta64[ns]")
    n = ns.shape[0]
    with atomic_path(path, inputs=inputs) as tmp:
        # Our chunks are already 100k rows each: the batcher would only re-buffer them.
        rec = rr.RecordingStream("epslog", recording_id=recording.recording_id or None, send_properties=True,
                                 batcher_config=rr.ChunkBatcherConfig.NEVER())  # fmt: skip
        try:
            rec.save(tmp, default_blueprint=blueprint(recording))
            for group in recording.groups:
                _send_group(rr, rec, group, ns, n)
            for entity, text in recording.documents.items():
                rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=True, strict=True)
            rec.flush()
        finally:
            rec.disconnect()
    return path


def _send_group(rr, rec, group: Group, ns: np.ndarray, n: int) -> None:
    colors, k = [], 0
    for s in group.series:
        if s.role == "measured":
            colors.append(MEASURED_COLORS[k % len(MEASURED_COLORS)])
            k += 1
        else:
            colors.append(COLORS[s.role])
    rec.log(
        group.path,
        rr.SeriesLines(colors=np.array(colors, dtype=np.uint32), names=[s.name for s in group.series]),
        static=True,
        strict=True,
    )
    width = len(group.series)
    values = np.empty((n, width), dtype=np.float64)
    for j, s in enumerate(group.series):
        values[:, j] = s.values
    # The descriptor of Scalars:scalars, and each slice's column built straight
    # from the values and precomputed offsets: rr.Scalars.columns(...).partition()
    # costs five times as much per slice.
    (template,) = rr.Scalars.columns(scalars=np.zeros(1))
    for a in range(0, n, SLICE_ROWS):
        b = min(a + SLICE_ROWS, n)
        column = rr.ComponentColumn(
            template.descriptor,
            rr.components.ScalarBatch(values[a:b].ravel()),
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


def open_viewer(path: str | Path) -> None:
    """Start the Rerun viewer on ``path`` in the background (the ``rerun`` of this environment)."""
    import subprocess
    import sys

    try:
        subprocess.Popen(
            [sys.executable, "-m", "rerun", str(path)],
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    except OSError as exc:
        raise OutputError(f"cannot start the Rerun viewer on {path}: {exc}") from None
