"""``epslog tune`` on log files: the bounds, the search or both, and the parameter file (:func:`tune_files`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import OptionError
from ..observers.methods import DEFAULT_METHOD
from ..params import Params
from ..references.bounds import BoundsEstimate, estimate_bounds
from ..references.settings import BoundsSettings, SensorSettings
from .run import TuneResult, search
from .settings import SearchSettings

if TYPE_CHECKING:
    from ..io import ReadOptions


@dataclass(frozen=True, kw_only=True)
class TuneReport:
    """What :func:`tune_files` did: the bounds and/or the search, and the file written.

    ``output`` is ``None`` where no file was asked for, or where the tuned
    values did worse on the held-out logs or blocks than the start
    (:attr:`held_out_worse`): values that fit only the tuning data are not
    written as a parameter file to use.
    """

    bounds: BoundsEstimate | None
    search: TuneResult | None
    params: Params
    output: object | None
    corrections: dict = None  # type: ignore[assignment]  # by log: its SensorCorrections

    @property
    def held_out_worse(self) -> bool:
        """Whether the search's tuned values score worse than the start on the held-out data."""
        r = self.search
        return bool(r is not None and r.holdout_start is not None and r.holdout_best is not None
                    and r.holdout_best > r.holdout_start)  # fmt: skip

    def format(self) -> str:
        """A readable summary (first a line per log and input whose offset or delay was undone)."""
        lines = [f"{name}: {line}" for name, c in (self.corrections or {}).items() for line in c.lines()]
        b = self.bounds
        if b is not None:
            lines += [
                f"bounds ({b.percentile:g}th percentile of a {1000 * b.window:g} ms Savitzky-Golay derivative, "
                f"margin {b.margin:g}):",
                f"  L1  measured {b.L1_measured:10.4g} Nm/s     -> L1 = {b.L1:.4g} Nm/s    (from T_d_ref of eq. 1a)",
                f"  L2  measured {b.L2_measured:10.4g} rad/s^2  -> L2 = {b.L2:.4g} rad/s^2 "
                f"(from {', '.join(sorted(set(b.L2_sources)))})",
                f"  gains (12): k1 = {b.gains.k1:.4g}, k2 = {b.gains.k2:.4g};  "
                f"(17): k3 = {b.gains.k3:.4g}, k4 = {b.gains.k4:.4g}",
            ]
        r = self.search
        if r is not None:
            def fmt(v):
                return "n/a" if v is None else f"{v:.5g}"

            lines += [
                f"search ({r.method}, {r.evaluations} evaluations, {r.population} a round, in {r.seconds:.1f} s, "
                f"stopped by {r.stopped_by}; held out: {r.holdout}):",
                "  objective = mean over logs of nrmse(rack_force) + nrmse(driver_torque)",
                f"  {'':10} {'start':>12} {'tuned':>12}",
                f"  {'tuning':10} {fmt(r.objective_start):>12} {fmt(r.objective_best):>12}",
                f"  {'held-out':10} {fmt(r.holdout_start):>12} {fmt(r.holdout_best):>12}",
            ]
            if self.held_out_worse:
                lines.append("  the tuned values do worse on the held-out data than the start: they fit the tuning "
                             "data, do not use them" + (" (written all the same: --force)" if self.output is not None
                                                        else " (no parameter file written)"))  # fmt: skip
            if not r.objective_best < r.objective_start:
                lines.append(f"  no candidate did better than the start on the tuning data: [{r.table}] is kept as it was")
            lines += [f"  {k:8} {r.start[k]:12.5g} -> {r.best[k]:.5g}" for k in r.best]
            if r.lower:
                lines.append("  floor: " + ", ".join(f"{k} >= {v:.4g}" for k, v in r.lower.items())
                             + " (the measured bounds: the search kept them; --below-bounds lifts the floor)")
            elif b is not None and {"L1", "L2"} & set(r.best):
                lines.append("  no floor: L1 and L2 were free to go below the measured bounds (--below-bounds)")
        if self.output is not None:
            lines.append(f"wrote {self.output}")
        return "\n".join(lines)


def tune_files(
    paths: Sequence[str | Path],
    *,
    bounds: BoundsSettings | None = None,
    search_settings: SearchSettings | None = None,
    params: Params | str | Path | None = None,
    method: str = DEFAULT_METHOD,
    holdout_paths: Sequence[str | Path] = (),
    read: ReadOptions | None = None,
    output: str | Path | None = None,
    progress: Callable[[int, float], None] | None = None,
    sensors: SensorSettings | None = None,
) -> TuneReport:
    """Read logs and run :func:`estimate_bounds` (``bounds``) and/or :func:`search` (``search_settings``).

    With both, the search starts from the measured bounds (times the
    margin) and keeps ``L1`` and ``L2`` at or above the measured ones,
    unless ``search_settings.below_bounds``.  ``output`` (a
    ``.toml`` path) receives the resulting parameter file, which ``--params``
    takes; the search's generator is seeded with ``search_settings.seed``.
    Each log's inputs are corrected first, as ``estimate`` corrects them
    (``sensors``: the hands-off windows where the torque sensor's offset is
    measured; the parameter file's offsets and delays otherwise).
    """
    from ..files import write_text
    from ..io import read_log
    from ..io.inputs import HOLDOUT_LOG, check_command_outputs

    if bounds is None and search_settings is None:
        raise OptionError("say what to tune: --bounds, --search or both")
    if output is not None and Path(output).suffix.lower() != ".toml":
        raise OptionError(f"{output}: the tuned parameter file must end in .toml")
    # before the logs are read and the search run
    check_command_outputs([output], logs=paths, params=params, read=read,
                          others=[(HOLDOUT_LOG, p) for p in holdout_paths])  # fmt: skip
    from ..params import load_params

    params = params if isinstance(params, Params) else load_params(params)
    if search_settings is not None:
        search_settings.keys_for(method)  # a key the method cannot vary: say so before reading the logs
    from ..io.options import with_sensor_delays
    from ..references.sensors import check_windows, correct_log

    sensors = sensors if sensors is not None else SensorSettings()
    check_windows(sensors, [str(p) for p in [*paths, *holdout_paths]])
    read = with_sensor_delays(read, params)
    corrected = {str(p): correct_log(read_log(p, read), params, sensors, name=str(p)) for p in [*paths, *holdout_paths]}
    logs = [corrected[str(p)][0] for p in paths]
    hold = [corrected[str(p)][0] for p in holdout_paths]
    b = estimate_bounds(logs, params, settings=bounds) if bounds is not None else None
    current = b.params if b is not None else params
    r = None
    if search_settings is not None:
        floor = None if b is None or search_settings.below_bounds else {"L1": b.L1_measured, "L2": b.L2_measured}
        r = search(logs, current, method=method, settings=search_settings, holdout_logs=hold,
                   rng=np.random.default_rng(search_settings.seed), lower=floor, progress=progress)  # fmt: skip
        current = r.params
    report = TuneReport(bounds=b, search=r, params=current, output=None,
                        corrections={name: c for name, (_, c) in corrected.items()})  # fmt: skip
    if output is not None and (not report.held_out_worse or search_settings.force):
        report = replace(report, output=write_text(output, current.to_toml(), inputs=[*paths, *holdout_paths]))
    return report
