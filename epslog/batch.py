"""Validation over many logs in parallel, and comparison with a baseline: ``epslog batch``.

:func:`run_batch` expands files, folders and globs into logs, validates each
(:func:`epslog.validation.validate_file`) in a pool of worker processes, checks
the gates on each, and optionally compares the metrics with an earlier
report.  One log that cannot be processed does not stop the batch: it is
reported as an error beside the others.

Exit code of a batch (:attr:`BatchResult.exit_code`): the worst of its logs
(3 a log could not be processed, worse than 1 a gate failed, worse than 0),
and at least 1 when a metric regressed against the baseline.
"""

from __future__ import annotations

import glob
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .errors import EXIT_GATE_FAILED, EXIT_INPUT, EXIT_OK, EpslogError, InputFileError
from .gates import Gate, GateResult, evaluate_gates
from .metrics import HIGHER_IS_BETTER
from .params import Params, load_params
from .settings import DEFAULT_COMPARE, DEFAULT_REGRESSION_TOL, BatchSettings
from .validation import ValidationResult
from .workers import default_jobs


@dataclass(kw_only=True, eq=False)
class LogOutcome:
    """What happened to one log of a batch.

    Attributes
    ----------
    path : str
        The log, as found.
    status : {'passed', 'failed', 'error'}
        ``failed``: a gate failed; ``error``: the log could not be processed.
    exit_code : int
        0, 1 (a gate failed) or the error's code (3 for bad input).
    result : ValidationResult or None
        The validation (traces decimated for plots); ``None`` on error.
    gates : list of GateResult
        The gates checked, in order.
    error : str or None
        The error message, on error.
    seconds : float
        Wall time spent on the log [s].
    warnings : list of str
        Warnings raised while reading or validating the log (for example
        from the reader), one line each.
    """

    path: str
    status: str
    exit_code: int
    result: ValidationResult | None = None
    gates: list[GateResult] = field(default_factory=list)
    error: str | None = None
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def failed_gates(self) -> list[GateResult]:
        """The gates that failed."""
        return [g for g in self.gates if g.failed]

    def to_dict(self) -> dict:
        """JSON-ready form (the validation in :meth:`ValidationResult.to_dict` form)."""
        return {
            "log": self.path,
            "status": self.status,
            "exit_code": self.exit_code,
            "error": self.error,
            "seconds": round(self.seconds, 6),
            "warnings": list(self.warnings),
            "gates": [g.to_dict() for g in self.gates],
            "result": None if self.result is None else self.result.to_dict(),
        }


@dataclass(frozen=True, kw_only=True)
class Regression:
    """A metric that got worse than in the baseline by more than the tolerance.

    Attributes
    ----------
    log : str
        The log.
    key : str
        ``quantity.metric`` (``@segment``), or ``status`` / ``quantity`` for
        a log that failed or a quantity that is no longer validated.
    old, new : float or None
        The values (``None``: undefined or missing).
    message : str
        One line for the user.
    change : str
        What was compared and how it changed, e.g. ``1 - r2 grew 16 % (0.01107
        -> 0.01287)``; the whole message for a status or a missing quantity.
    """

    log: str
    key: str
    old: float | None
    new: float | None
    message: str
    change: str = ""

    @property
    def group(self) -> str:
        """The quantity (``@segment``) the regression belongs to, or the key itself (``status``)."""
        quantity, _, rest = self.key.partition(".")
        return quantity + rest[rest.index("@"):] if "@" in rest else quantity

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"log": self.log, "key": self.key, "old": self.old, "new": self.new, "message": self.message,
                "change": self.change}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class BaselineComparison:
    """The outcome of comparing a batch with an earlier report.

    Attributes
    ----------
    baseline : str
        The earlier report's path.
    tolerance : float
        Relative worsening allowed [-].
    metrics : tuple of str
        The metrics compared.
    regressions : list of Regression
        What got worse.
    notes : list of str
        Logs new in this batch or gone from it, metrics that improved a lot.
    compared : int
        Number of values compared.
    """

    baseline: str
    tolerance: float
    metrics: tuple[str, ...]
    regressions: list[Regression]
    notes: list[str]
    compared: int

    def grouped(self) -> list[tuple[str, str, list[Regression]]]:
        """The regressions by log and quantity (``@segment``): ``(log, quantity, regressions)``, in order found."""
        groups: dict[tuple[str, str], list[Regression]] = {}
        for r in self.regressions:
            groups.setdefault((r.log, r.group), []).append(r)
        return [(log, q, regs) for (log, q), regs in groups.items()]

    def lines(self, log: str | None = None) -> list[str]:
        """One line per log and quantity (of ``log`` alone, if given), listing what got worse in its metrics."""
        out = []
        for name, q, regs in self.grouped():
            if log is not None and name != log:
                continue
            if regs[0].change and regs[0].key != q:
                out.append(f"{name}: {q}: " + "; ".join(r.change for r in regs)
                           + f" (tolerance {100 * self.tolerance:g} %)")  # fmt: skip
            else:
                out += [r.message for r in regs]
        return out

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"baseline": self.baseline, "tolerance": self.tolerance, "metrics": list(self.metrics),
                "compared": self.compared, "regressions": [r.to_dict() for r in self.regressions],
                "notes": list(self.notes)}  # fmt: skip


@dataclass(kw_only=True, eq=False)
class BatchResult:
    """The outcome of :func:`run_batch`.

    Attributes
    ----------
    outcomes : list of LogOutcome
        One per log (and per path argument that named no log), input order.
    settings : BatchSettings
        How the logs were validated and compared.
    params_source : str
        Where the parameters came from.
    jobs : int
        Worker processes used.
    seconds : float
        Wall time [s].
    baseline : BaselineComparison or None
        The comparison with ``--baseline``, if asked.
    skipped : list of str
        Files the folders and globs held that epslog itself wrote
        (estimates), left out (:func:`written_by_epslog`).
    """

    outcomes: list[LogOutcome]
    settings: BatchSettings
    params_source: str
    jobs: int
    seconds: float
    baseline: BaselineComparison | None = None
    skipped: list[str] = field(default_factory=list)

    @property
    def method(self) -> str:
        """The estimator."""
        return self.settings.method

    @property
    def skip(self) -> float:
        """The start-up transient skipped [s]."""
        return self.settings.validation.skip

    @property
    def gates(self) -> tuple[Gate, ...]:
        """The gates checked on each log."""
        return self.settings.gates

    @property
    def exit_code(self) -> int:
        """The worst log's exit code, at least 1 on a baseline regression."""
        code = max((o.exit_code for o in self.outcomes), default=EXIT_OK)
        if self.baseline is not None and self.baseline.regressions:
            code = max(code, EXIT_GATE_FAILED)
        return code

    def counts(self) -> dict[str, int]:
        """How many logs passed, failed a gate, or could not be processed."""
        out = {"passed": 0, "failed": 0, "error": 0}
        for o in self.outcomes:
            out[o.status] += 1
        return out

    def summary(self) -> str:
        """One line: counts, regressions, exit code."""
        c = self.counts()
        text = (f"{_count(len(self.outcomes), 'log')}: {c['passed']} passed, {c['failed']} failed a gate, "
                f"{_count(c['error'], 'error')}")  # fmt: skip
        if self.baseline is not None:
            text += f"; {_count(len(self.baseline.regressions), 'regression')} against {self.baseline.baseline}"
        return text + f"; exit code {self.exit_code}"

    def to_dict(self) -> dict:
        """The JSON report: the options, every log's result, the baseline comparison."""
        return {
            "epslog": __version__,
            "kind": "epslog batch report",
            "method": self.method,
            "settings": self.settings.validation.to_dict(),
            "params": self.params_source,
            "jobs": self.jobs,
            "seconds": round(self.seconds, 6),
            "gates": [g.text for g in self.gates],
            "counts": self.counts(),
            "exit_code": self.exit_code,
            "logs": [o.to_dict() for o in self.outcomes],
            "skipped": list(self.skipped),
            "baseline": None if self.baseline is None else self.baseline.to_dict(),
        }


def _count(n: int, noun: str) -> str:
    """``1 log``, ``0 logs``, ``2 logs``."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


# ---------------------------------------------------------------------------
# Finding the logs


def _log_suffixes() -> tuple[str, ...]:
    from .io import suffixes

    return tuple(sorted(suffixes()))


def collect_logs(paths: Iterable[str | Path], *, skipped: list[str] | None = None) -> tuple[list[str], list[LogOutcome]]:
    """Expand files, folders (searched recursively for log suffixes) and globs.

    A folder that is itself one log (a ROS 2 bag directory) is that log, and
    a search does not look inside it for its storage files.  A folder or a
    glob leaves out the files epslog itself wrote (:func:`written_by_epslog`:
    estimates), which are no logs; their paths go to ``skipped`` if given.
    A file named on its own is taken as it is.

    Returns
    -------
    (list of str, list of LogOutcome)
        The log paths, in the order given (each once), and an error outcome
        for each argument that names no log.
    """
    suffixes = _log_suffixes()
    found: list[str] = []
    errors: list[LogOutcome] = []
    seen: set[str] = set()

    def add(p: Path, *, searched: bool = True) -> None:
        key = os.path.realpath(p)
        if key in seen:
            return
        seen.add(key)
        if searched and p.is_file() and written_by_epslog(p) is not None:
            if skipped is not None:
                skipped.append(str(p))
        else:
            found.append(str(p))

    for raw in paths:
        arg = str(raw)
        p = Path(arg)
        if p.is_dir() and _log_directory(p):
            add(p)
        elif p.is_dir():
            files = _logs_in(p, suffixes)
            if not files:
                errors.append(_error(arg, InputFileError(
                    f"{arg}: no log files in this folder (looked for {', '.join(suffixes)})")))  # fmt: skip
            before = len(found)
            for f in files:
                add(f)
            if files and len(found) == before and all(written_by_epslog(f) for f in files):
                errors.append(_error(arg, InputFileError(
                    f"{arg}: no log files in this folder, only {len(files)} written by epslog (estimates)")))  # fmt: skip
        elif p.exists():
            add(p, searched=False)
        elif glob.has_magic(arg):
            files = sorted(Path(f) for f in glob.glob(arg, recursive=True)
                           if Path(f).is_file() or _log_directory(Path(f)))  # fmt: skip
            if not files:
                errors.append(_error(arg, InputFileError(f"{arg}: no file matches this pattern")))
            for f in files:
                add(f)
        else:
            errors.append(_error(arg, InputFileError(f"{arg}: no such file or folder")))
    return found, errors


def written_by_epslog(path: str | Path) -> str | None:
    """What output of epslog's ``path`` is (``'estimate'``), or ``None`` for a file epslog did not write.

    Told by what epslog writes into the file, not by its name: an estimate
    Parquet file's schema metadata (``epslog.method``), an estimate CSV
    file's header (exactly :attr:`epslog.observers.run.Estimates.COLUMNS`).
    A simulated log (``epslog simulate``) is a log, and ``None``.  A file
    that cannot be read is ``None`` too: the reader reports it.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            import pyarrow as pa
            import pyarrow.parquet as pq

            try:
                meta = pq.read_schema(path).metadata or {}
            except (pa.ArrowException, ValueError):
                return None
            return "estimate" if b"epslog.method" in meta else None
        if suffix in (".csv", ".tsv", ".txt"):
            from .observers.run import Estimates

            with open(path, "rb") as f:
                head = f.readline(4096).decode("utf-8", "replace").strip().lstrip("\ufeff")
            return "estimate" if tuple(n.strip() for n in head.split(",")) == Estimates.COLUMNS else None
    except OSError:
        return None
    return None


def _log_directory(path: Path) -> bool:
    from .io.registry import directory_format

    return directory_format(path) is not None


def _logs_in(folder: Path, suffixes: Sequence[str]) -> list[Path]:
    """The log files and log directories below ``folder``, sorted; hidden ones left out."""
    found = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for d in list(dirs):
            if _log_directory(here / d):
                found.append(here / d)
                dirs.remove(d)  # its storage files belong to it
        found += [here / f for f in files if not f.startswith(".") and Path(f).suffix.lower() in suffixes]
    return sorted(found)


def _error(path: str, exc: BaseException, seconds: float = 0.0) -> LogOutcome:
    if isinstance(exc, EpslogError):
        return LogOutcome(path=path, status="error", exit_code=exc.exit_code, error=str(exc), seconds=seconds)
    return LogOutcome(path=path, status="error", exit_code=EXIT_INPUT, seconds=seconds,
                      error=f"{path}: internal error: {type(exc).__name__}: {exc}")  # fmt: skip


# ---------------------------------------------------------------------------
# Running


@dataclass(frozen=True, kw_only=True)
class _Job:
    """Everything a worker needs to validate one log (picklable)."""

    params: Params
    settings: BatchSettings


def _validate_one(path: str, job: _Job) -> LogOutcome:
    """Validate one log; never raises for a bad log (top level: runs in the workers)."""
    import warnings

    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        outcome = _validate_caught(path, job, start)
    outcome.warnings = [f"{path}: {w.message}" if not str(w.message).startswith(path) else str(w.message)
                        for w in caught]  # fmt: skip
    return outcome


def _validate_caught(path: str, job: _Job, start: float) -> LogOutcome:
    from .validation import validate_file

    s = job.settings
    try:
        result = validate_file(path, params=job.params, method=s.method, settings=s.validation, read=s.read,
                               trace_points=s.trace_points)
    except Exception as exc:  # one bad log must not stop the batch; it is reported
        return _error(path, exc, time.perf_counter() - start)
    gate_results = evaluate_gates(s.gates, result)
    failed = any(g.failed for g in gate_results)
    return LogOutcome(
        path=path,
        status="failed" if failed else "passed",
        exit_code=EXIT_GATE_FAILED if failed else EXIT_OK,
        result=result.decimated(s.trace_points),
        gates=gate_results,
        seconds=time.perf_counter() - start,
    )


def _warm_worker(method: str) -> None:
    """Worker initializer: one Arrow thread, freed memory kept, the kernel of ``method`` loaded once."""
    import pyarrow as pa

    from .workers import retain_freed_memory

    retain_freed_memory()
    pa.set_cpu_count(1)  # a worker among N on N cores (the fork server's environment says so too)

    from .io import read_log  # noqa: F401
    from .observers.run import load_kernels

    load_kernels(method)


def run_batch(
    paths: Iterable[str | Path],
    *,
    params: Params | str | Path | None = None,
    settings: BatchSettings | None = None,
    progress: Callable[[LogOutcome], None] | None = None,
) -> BatchResult:
    """Validate many logs in parallel and check the gates on each.

    Parameters
    ----------
    paths : iterable of str or Path
        Log files, folders (searched recursively for log files) and glob
        patterns (``logs/**/*.parquet``).
    params : Params or path, optional
        Parameters for every log (a bad parameter file stops the batch before
        it starts: it is not one log's fault).
    settings : BatchSettings, optional
        The method, how each log is read and validated, the gates, the
        workers and the baseline to compare with (the defaults of
        :class:`~epslog.settings.BatchSettings` if not given).  A metric of a
        log that got worse than in the baseline by more than
        ``regression_tol`` (relative) is a regression.
    progress : callable, optional
        Called with each :class:`LogOutcome` as it finishes.

    Returns
    -------
    BatchResult
        Outcomes in the order of the logs found.

    Raises
    ------
    EpslogError
        The parameters or the baseline file are invalid (before any log is
        run), or the cluster cannot be reached.
    """
    start = time.perf_counter()
    settings = settings if settings is not None else BatchSettings()
    params = params if isinstance(params, Params) else load_params(params)
    old = load_baseline(settings.baseline) if settings.baseline is not None else None
    skipped: list[str] = []
    found, errors = collect_logs(paths, skipped=skipped)
    job = _Job(params=params, settings=settings)
    for e in errors:
        if progress is not None:
            progress(e)
    done: dict[str, LogOutcome] = {}
    if settings.cluster is not None:
        n_jobs = _run_on_cluster(settings.cluster, found, job, done, progress, timeout=settings.cluster_timeout)
    else:
        n_jobs = min(settings.jobs or default_jobs(), max(1, len(found)))
        _run_local(found, job, done, progress, jobs=n_jobs)
    # Arguments that named no log keep their place before the logs found.
    outcomes = errors + [done[p] for p in found]
    result = BatchResult(outcomes=outcomes, settings=settings, params_source=params.source, jobs=n_jobs, seconds=0.0,
                         skipped=skipped)  # fmt: skip
    if old is not None:
        result.baseline = compare_with_baseline(outcomes, old, baseline=str(settings.baseline),
                                                tolerance=settings.regression_tol, metrics=settings.compare)  # fmt: skip
    result.seconds = time.perf_counter() - start
    return result


def _run_local(found: Sequence[str], job: _Job, done: dict, progress, *, jobs: int) -> None:
    """Validate ``found`` in this process (``jobs == 1``) or in a pool of ``jobs`` worker processes."""
    if jobs == 1:
        for path in found:
            done[path] = _validate_one(path, job)
            if progress is not None:
                progress(done[path])
        return
    from concurrent.futures import as_completed

    from .workers import started_pool, starting

    # an interrupt (or any error here) kills and reaps the workers at once, not after their queued tasks
    with started_pool(jobs, job.settings.method, initializer=_warm_worker, initargs=(job.settings.method,)) as pool:
        with starting():
            futures = {pool.submit(_validate_one, path, job): path for path in found}
        for fut in as_completed(futures):
            path = futures[fut]
            try:
                done[path] = fut.result()
            except Exception as exc:  # a worker that died (killed, out of memory)
                done[path] = _error(path, EpslogError(f"{path}: the worker process failed: {exc}"))
            if progress is not None:
                progress(done[path])


def _run_on_cluster(address: str, found: Sequence[str], job: _Job, done: dict, progress, *, timeout: float) -> int:
    """Validate ``found`` as tasks on the Dask scheduler at ``address``; returns the worker count."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise EpslogError("--cluster needs the 'distributed' package: pip install 'epslog[cluster]'") from None
    try:
        client = Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise EpslogError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    with client:
        workers = len(client.scheduler_info().get("workers", {}))
        absolute = [str(Path(p).resolve()) for p in found]
        futures = client.map(_validate_one, absolute, job=job, pure=False)
        by_future = dict(zip(futures, found))
        for fut in as_completed(futures):
            path = by_future[fut]
            try:
                outcome = fut.result()
                outcome.path = path
            except Exception as exc:  # a worker that died, or a task the scheduler lost
                outcome = _error(path, EpslogError(f"{path}: the cluster task failed: {exc}"))
            done[path] = outcome
            if progress is not None:
                progress(outcome)
    return workers


# ---------------------------------------------------------------------------
# Baseline


def load_baseline(path: str | Path) -> dict[str, dict]:
    """Read an earlier report: a ``batch`` JSON report or a ``validate --json`` file.

    Returns
    -------
    dict of str to dict
        By log path: ``{"status": ..., "result": <validation dict or None>}``.

    Raises
    ------
    InputFileError
        Missing, not JSON, or not an epslog report.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputFileError(f"baseline {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"baseline {path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputFileError(f"baseline {path}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    if isinstance(data, dict) and isinstance(data.get("logs"), list):
        out = {}
        for i, entry in enumerate(data["logs"]):
            if not (isinstance(entry, dict) and isinstance(entry.get("log"), str)):
                raise InputFileError(f"baseline {path}: entry {i + 1} of 'logs' has no 'log' name")
            out[entry["log"]] = {"status": entry.get("status"), "result": entry.get("result")}
        return out
    if isinstance(data, dict) and isinstance(data.get("quantities"), dict) and isinstance(data.get("log"), str):
        return {data["log"]: {"status": "passed", "result": data}}
    raise InputFileError(f"baseline {path}: not an epslog report (no 'logs' list, nor a validate result)")


def _badness(metric: str, value) -> float | None:
    """A number that grows as ``metric`` gets worse; ``None`` if undefined."""
    if value is None:
        return math.inf if metric == "convergence_s" else None
    v = float(value)
    if metric in HIGHER_IS_BETTER:
        return 1.0 - v
    if metric in ("bias", "lag_s"):
        return abs(v)
    return v


def _match(path: str, old: Mapping[str, dict]) -> str | None:
    if path in old:
        return path
    by_name = [k for k in old if Path(k).name == Path(path).name]
    return by_name[0] if len(by_name) == 1 else None


def compare_with_baseline(
    outcomes: Sequence[LogOutcome],
    old: Mapping[str, dict],
    *,
    baseline: str,
    tolerance: float = DEFAULT_REGRESSION_TOL,
    metrics: Sequence[str] = DEFAULT_COMPARE,
) -> BaselineComparison:
    """Flag the metrics that got worse than in ``old`` by more than ``tolerance``.

    A metric regresses when ``bad_new - bad_old > tolerance * |bad_old|``
    (plus 1e-12 for rounding), where ``bad`` is the metric itself for the
    error metrics, ``1 - value`` for ``r2``, ``pearson`` and ``in_band``,
    ``|value|`` for ``bias`` and ``lag_s``, and infinite for a convergence
    time of an estimate that never converged.  Each regression says what
    was compared and by how much it grew (:attr:`Regression.change`), and
    :meth:`BaselineComparison.lines` groups them by log and quantity.  Logs are matched by path,
    else by file name when that is unique.  A log that was processed in the
    baseline but fails now, and a quantity validated then but not now, are
    regressions too.
    """
    regressions: list[Regression] = []
    notes: list[str] = []
    compared = 0
    matched: set[str] = set()
    for o in outcomes:
        key = _match(o.path, old)
        if key is None:
            notes.append(f"{o.path}: not in the baseline")
            continue
        matched.add(key)
        before = old[key].get("result")
        if o.result is None:
            if before is not None:
                regressions.append(Regression(log=o.path, key="status", old=None, new=None,
                                              message=f"{o.path}: processed in the baseline, now an error: {o.error}"))  # fmt: skip
            continue
        if before is None:
            notes.append(f"{o.path}: an error in the baseline, processed now")
            continue
        now = o.result.to_dict()
        spans = [(None, before.get("quantities") or {}, now["quantities"])]
        for name, seg in (now.get("segments") or {}).items():
            old_seg = (before.get("segments") or {}).get(name)
            if old_seg is not None:
                spans.append((name, old_seg.get("quantities") or {}, seg["quantities"]))
        for seg_name, old_q, new_q in spans:
            where = f"@{seg_name}" if seg_name else ""
            for q, old_m in old_q.items():
                if q not in new_q:
                    regressions.append(Regression(log=o.path, key=f"{q}{where}", old=None, new=None,
                                                  message=f"{o.path}: {q}{where} was validated in the baseline, "
                                                          f"not now ({o.result.missing.get(q, 'no reference')})"))  # fmt: skip
                    continue
                for metric in metrics:
                    a, b = old_m.get(metric), new_q[q].get(metric)
                    bad_a, bad_b = _badness(metric, a), _badness(metric, b)
                    if bad_a is None or bad_b is None:
                        continue
                    compared += 1
                    if bad_a == math.inf:
                        continue
                    limit = bad_a + tolerance * abs(bad_a) + 1e-12
                    if bad_b > limit:
                        change = _change(metric, a, b, bad_a, bad_b)
                        regressions.append(Regression(
                            log=o.path, key=f"{q}.{metric}{where}", old=a, new=b, change=change,
                            message=f"{o.path}: {q}.{metric}{where} got worse: {change}, "
                                    f"tolerance {100 * tolerance:g} %",
                        ))  # fmt: skip
    for key in old:
        if key not in matched:
            notes.append(f"{key}: in the baseline, not in this batch")
    return BaselineComparison(baseline=baseline, tolerance=tolerance, metrics=tuple(metrics),
                              regressions=regressions, notes=notes, compared=compared)  # fmt: skip


def _num(v) -> str:
    return "undefined" if v is None else f"{float(v):.6g}"


def _compared(metric: str) -> str:
    """What the comparison measures of ``metric`` (see :func:`_badness`)."""
    if metric in HIGHER_IS_BETTER:
        return f"1 - {metric}"
    if metric in ("bias", "lag_s"):
        return f"|{metric}|"
    return metric


def _change(metric: str, a, b, bad_a: float, bad_b: float) -> str:
    """``1 - r2 grew 16 % (0.01107 -> 0.01287)``: the compared quantity, its relative growth and its values."""
    what = _compared(metric)
    if bad_b == math.inf:
        return f"{what} undefined now (never reached), {_num(bad_a)} in the baseline"
    values = f"({bad_a:.4g} -> {bad_b:.4g})"
    if what != metric:
        values = f"({bad_a:.4g} -> {bad_b:.4g}; {metric} {_num(a)} -> {_num(b)})"
    if bad_a == 0:
        return f"{what} grew from 0 {values}"
    return f"{what} grew {100 * (bad_b - bad_a) / abs(bad_a):.3g} % {values}"
