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

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import EXIT_GATE_FAILED, EXIT_OK, EpslogError
from ..params import Params, load_params
from ..runtime.workers import default_jobs
from ..validation.gates import Gate, evaluate_gates
from ..version import __version__
from .baseline import BaselineComparison, compare_with_baseline, load_baseline
from .logs import collect_logs
from .outcome import LogOutcome, error_outcome
from .settings import BatchSettings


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
    from ..validation.validate import validate_file

    s = job.settings
    try:
        result = validate_file(path, params=job.params, method=s.method, settings=_own_windows(s.validation, path),
                               read=s.read, trace_points=s.trace_points, signals=True)  # fmt: skip
    except Exception as exc:  # one bad log must not stop the batch; it is reported
        return error_outcome(path, exc, time.perf_counter() - start)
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


def _own_windows(validation, path: str):
    """``validation`` with the --hands-off windows of the log at ``path`` alone: those naming another log of the
    batch (checked against them all before any is run) are not this log's."""
    from dataclasses import replace

    sensors = validation.sensors
    own = tuple(w for w in sensors.hands_off if w.applies_to(path))
    return validation if own == sensors.hands_off else replace(validation, sensors=replace(sensors, hands_off=own))


def _warm_worker(method: str, alone: bool = False) -> None:
    """Worker initializer: one Arrow thread (unless the worker runs ``alone``), freed memory kept, the kernel of
    ``method`` loaded once."""
    import pyarrow as pa

    from ..runtime.memory import retain_freed_memory

    retain_freed_memory()
    if not alone:
        pa.set_cpu_count(1)  # a worker among N on N cores (the fork server's environment says so too)

    from ..io import read_log  # noqa: F401
    from ..observers.run import load_kernels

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
        :class:`~epslog.batch.settings.BatchSettings` if not given).  A metric of a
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
    from ..references.sensors import check_windows

    if found:
        check_windows(settings.validation.sensors, found)  # a window naming none of the logs: before any is run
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
    """Validate ``found`` in a pool of ``jobs`` worker processes, each log one task.

    Even one job runs in a worker: a reader that aborts the process or spins
    in compiled code, or a log over its time limit (:meth:`BatchSettings.limit_for`), is then that
    log's error, and the batch goes on (the pool replaces the worker).
    """
    from ..runtime.workers import WorkerLost
    from .workers import started_pool

    if not found:
        return
    limits = [job.settings.limit_for(path) for path in found]
    # an interrupt (or any error here) kills and reaps the workers at once, not after their queued tasks
    with started_pool(jobs, job.settings.method, initializer=_warm_worker,
                      initargs=(job.settings.method, jobs == 1)) as pool:
        for i, ok, value in pool.run(_validate_one, [(path, job) for path in found], limits=limits):
            path = found[i]
            if ok:
                done[path] = value
            elif isinstance(value, WorkerLost):
                done[path] = error_outcome(path, EpslogError(_lost_message(path, value, job.settings)), value.seconds)
            else:  # _validate_one reports a bad log itself: this is epslog's own failure in the worker
                done[path] = error_outcome(path, value)
            if progress is not None:
                progress(done[path])


def _lost_message(path: str, lost, settings: BatchSettings) -> str:
    """The error of a log whose worker died or was stopped (:class:`~epslog.runtime.workers.WorkerLost`)."""
    if lost.limit is not None:
        from .settings import LOG_TIMEOUT_FLOOR, LOG_TIMEOUT_PER_MB

        rule = "--log-timeout" if settings.log_timeout is not None else \
            f"the limit of a log of its size: {LOG_TIMEOUT_FLOOR:g} s and {LOG_TIMEOUT_PER_MB:g} s per MB, --log-timeout"  # fmt: skip
        return f"{path}: took longer than {lost.limit:.4g} s ({rule}); its worker was stopped"
    import signal

    if lost.signum == signal.SIGABRT:
        how = "the reader aborted the process (SIGABRT), as a compiled reader does on a corrupt file"
    else:
        how = f"the worker process validating it {lost.how}"
    return f"{path}: {how}"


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
                outcome = error_outcome(path, EpslogError(f"{path}: the cluster task failed: {exc}"))
            done[path] = outcome
            if progress is not None:
                progress(outcome)
    return workers
