"""A batch against an earlier report: the metrics that got worse than the tolerance (``batch --baseline``).

What is compared is the metric itself for the error metrics, ``1 - r2`` and
``1 - pearson`` for those that approach 1, ``|bias|`` and ``|lag_s|``; the
tolerance is relative to the baseline's value of that.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError, a_or_an
from ..files import read_bounded
from ..metrics.names import HIGHER_IS_BETTER
from .outcome import LogOutcome
from .settings import DEFAULT_COMPARE, DEFAULT_REGRESSION_TOL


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
    growth : float or None
        The relative growth of what was compared (0.16; ``inf`` from 0 or to
        undefined); ``None`` for a status or a missing quantity.
    """

    log: str
    key: str
    old: float | None
    new: float | None
    message: str
    change: str = ""
    growth: float | None = None

    @property
    def metric(self) -> str:
        """The metric (``rmse``), or the empty string for a status or a missing quantity."""
        return self.key.partition(".")[2].partition("@")[0]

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

    def lines(self, log: str | None = None, *, detail: bool = False) -> list[str]:
        """One line per log and quantity (of ``log`` alone, if given), naming the metrics that got worse.

        Metrics that grew by the same share are named together (``rmse, nrmse,
        nrmse_peak +37.4 %``: the normalised ones follow the RMSE); with
        ``detail``, each with what was compared and its values.
        """
        out = []
        for name, q, regs in self.grouped():
            if log is not None and name != log:
                continue
            if not (regs[0].change and regs[0].key != q):
                out += [r.message for r in regs]
            elif detail:
                out.append(f"{name}: {q}: " + "; ".join(r.change for r in regs)
                           + f" (tolerance {100 * self.tolerance:g} %)")  # fmt: skip
            else:
                out.append(f"{name}: {q}: {_growths(regs)} (tolerance {100 * self.tolerance:g} %)")
        return out

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"baseline": self.baseline, "tolerance": self.tolerance, "metrics": list(self.metrics),
                "compared": self.compared, "regressions": [r.to_dict() for r in self.regressions],
                "notes": list(self.notes)}  # fmt: skip


def load_baseline(path: str | Path) -> dict[str, dict]:
    """Read an earlier report: a ``batch`` JSON report or a ``validate --json`` file.

    Returns
    -------
    dict of str to dict
        By log path: ``{"status": ..., "result": <validation dict or None>}``.

    Raises
    ------
    InputFileError
        Missing, no regular file, larger than ``SIZE_LIMITS["baseline"]``
        (:data:`epslog.files.SIZE_LIMITS`), not JSON (a log given by mistake
        is named by its format), or not an epslog report.
    """
    path = Path(path)
    data = read_bounded(path, kind="baseline", error=InputFileError, label=f"baseline {path}")
    try:
        data = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputFileError(f"baseline {path}: {_what_it_is(data)}, not a JSON report; {BASELINE_IS}") from None
    except json.JSONDecodeError as exc:
        raise InputFileError(f"baseline {path}: not valid JSON ({exc.msg} at line {exc.lineno}); "
                             f"{BASELINE_IS}") from None  # fmt: skip
    if isinstance(data, dict) and isinstance(data.get("logs"), list):
        out = {}
        for i, entry in enumerate(data["logs"]):
            if not (isinstance(entry, dict) and isinstance(entry.get("log"), str)):
                raise InputFileError(f"baseline {path}: entry {i + 1} of 'logs' has no 'log' name")
            out[entry["log"]] = {"status": entry.get("status"), "result": entry.get("result")}
        return out
    if isinstance(data, dict) and isinstance(data.get("quantities"), dict) and isinstance(data.get("log"), str):
        return {data["log"]: {"status": "passed", "result": data}}
    raise InputFileError(f"baseline {path}: not an epslog report (no 'logs' list, nor a validate result); "
                         f"{BASELINE_IS}")  # fmt: skip


#: What ``--baseline`` takes, for the messages refusing a file.
BASELINE_IS = "a baseline is an earlier JSON report: batch --report FILE.json, or validate --json FILE"


def _what_it_is(data: bytes) -> str:
    """What a file that is not UTF-8 text is, by its magic bytes: ``"a Parquet file"``, else ``"a binary file"``."""
    from ..io.registry import FORMATS

    for fmt in FORMATS:
        if fmt.magic is not None and data.startswith(fmt.magic):
            return f"{a_or_an(fmt.display)} file"
    return "a binary file (not UTF-8 text)"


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
                        growth = math.inf if bad_a == 0 or bad_b == math.inf else (bad_b - bad_a) / abs(bad_a)
                        change = _change(metric, a, b, bad_a, bad_b, growth)
                        regressions.append(Regression(
                            log=o.path, key=f"{q}.{metric}{where}", old=a, new=b, change=change, growth=growth,
                            message=f"{o.path}: {q}.{metric}{where} got worse: {change}, "
                                    f"tolerance {100 * tolerance:g} %",
                        ))  # fmt: skip
    for key in old:
        if key not in matched:
            notes.append(f"{key}: in the baseline, not in this batch")
    return BaselineComparison(baseline=baseline, tolerance=tolerance, metrics=tuple(metrics),
                              regressions=regressions, notes=notes, compared=compared)  # fmt: skip


def _growths(regs: list[Regression]) -> str:
    """``rmse, nrmse +37.4 %; max_abs +116 %``: the metrics of ``regs`` by their growth, largest first."""
    by: dict[str, list[str]] = {}
    size: dict[str, float] = {}  # each label's growth, to order them by
    for r in regs:
        g = math.inf if r.growth is None else r.growth
        label = "now undefined" if g == math.inf else f"+{100 * g:.3g} %"
        by.setdefault(label, []).append(r.metric)
        size[label] = max(size.get(label, g), g)
    return "; ".join(f"{', '.join(by[label])} {label}" for label in sorted(by, key=lambda label: -size[label]))


def _num(v) -> str:
    return "undefined" if v is None else f"{float(v):.6g}"


def _compared(metric: str) -> str:
    """What the comparison measures of ``metric`` (see :func:`_badness`)."""
    if metric in HIGHER_IS_BETTER:
        return f"1 - {metric}"
    if metric in ("bias", "lag_s"):
        return f"|{metric}|"
    return metric


def _change(metric: str, a, b, bad_a: float, bad_b: float, growth: float) -> str:
    """``1 - r2 grew 16 % (0.01107 -> 0.01287)``: the compared quantity, its relative ``growth`` and its values."""
    what = _compared(metric)
    if bad_b == math.inf:
        return f"{what} undefined now (never reached), {_num(bad_a)} in the baseline"
    values = f"({bad_a:.4g} -> {bad_b:.4g})"
    if what != metric:
        values = f"({bad_a:.4g} -> {bad_b:.4g}; {metric} {_num(a)} -> {_num(b)})"
    if bad_a == 0:
        return f"{what} grew from 0 {values}"
    return f"{what} grew {100 * growth:.3g} % {values}"
