"""Every method validated on one log, side by side: ``validate --method all`` (:func:`compare_methods`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..log import Log
from ..observers.methods import METHODS, get_method
from ..params import Params, load_params
from ..quantities import UNITS
from .result import ValidationResult, format_value
from .settings import ValidationSettings
from .validate import validate_log

if TYPE_CHECKING:
    from ..io import ReadOptions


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
        from ..files import write_json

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
                values = [format_value(metrics.value(k)) if metrics else "-" for k in COMPARE_METRICS]
                label = f"{q} [{UNITS[q]}]" if i == 0 else ""
                rows.append((label, "*" if self.best.get(q) == m else "", m, *values))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        for row in rows:
            cells = [row[0].ljust(widths[0]), row[1].rjust(1), row[2].ljust(widths[2])]
            cells += [c.rjust(w) for c, w in zip(row[3:], widths[3:])]
            lines.append("  " + " ".join(cells))
        lines.append("")
        lines.append("references: " + "; ".join(f"{q}: {src}" for q, src in first.references.items()))
        for m, r in self.results.items():
            if r.diagnosis is not None and r.diagnosis.message:
                lines.append(f"verdict ({m}): {r.diagnosis.message}")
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
    from ..io import read_log
    from ..io.options import with_sensor_delays
    from ..io.plausible import issue
    from ..references.plausible import check_plant
    from ..references.sensors import check_windows

    if settings is not None:
        check_windows(settings.sensors, [str(path)])
    params = params if isinstance(params, Params) else load_params(params)
    log = read_log(path, with_sensor_delays(read, params))  # the parameter file's delays, applied as it is read
    issue(check_plant(log, params), log)
    return compare_methods(log, params, methods=methods, settings=settings, name=str(path))
