"""The testbed's own plant from its own logs: ``epslog identify``.

Each equation of the plant (``docs/model.md``) is linear in its parameters,
so each is fitted by least squares on the log's channels
(``docs/identification.md`` gives the derivation and the limits):

* eq. (13) with (1b)'s kinematics, ``dy2/dt = k_s (omega_s - omega_m / r_m)``:
  ``k_s`` and ``r_m`` from the torque sensor, the wheel velocity and the
  motor velocity;
* eq. (1b), ``J_t d(omega_t)/dt + d_m omega_t + r_t (F + F_c tanh(omega_t / v_c)) = y2 + r_m T_m``
  with ``omega_t = omega_m / r_m`` and ``F`` from the rack force sensor:
  ``J_t``, ``d_m``, ``r_t`` and the rack's Coulomb friction ``F_c``;
* eq. (1a), ``J_s d(omega_s)/dt + d_s omega_s = T_d - y2``: ``J_s``, ``d_s``,
  with a measured driver torque (a steering robot's ``driver_torque``
  channel) or over release-test windows, where ``T_d = 0``.

Eq. (13) is fitted by two-stage least squares instead (unless
``IdentifySettings.instruments`` is off), its regressors lagged past the
filter window as instruments, which the velocities' sensor noise does not
bias.
Every regressor and every regressand is filtered by the same zero-phase
Savitzky-Golay filter (the derivatives by its derivative form), so that the
filter, applied to both sides of a linear equation, leaves it true.  Each
log has an intercept of its own in each equation (the sensors' offsets).
The standard errors come from the scores summed over blocks of samples much
longer than the filter, which keeps them honest with the filter's correlated
residuals.  Several logs are fitted jointly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import DataError, EpslogError, OptionError
from ..log import REQUIRED, Log
from ..log import UNITS as UNITS_LOG
from ..params import PARAM_UNITS, Params, load_params, with_plant
from ..references.residuals import CHANNELS, RESIDUAL_UNITS, Prepared, prepare
from .regression import EquationFit, Rows, Solution, instrumented, solve
from .settings import HandsOff, IdentifySettings

#: Where each equation's parameters come from, and the channels it needs.
EQUATIONS = {
    "13": ("eq. (13)", ("k_s", "r_m"), CHANNELS["13"]),
    "1b": ("eq. (1b)", ("J_t", "d_m", "r_t", "F_c"), CHANNELS["1b"]),
    "1a": ("eq. (1a)", ("J_s", "d_s"), CHANNELS["1a"]),
}
#: Units of the plant keys, for the outputs.
UNITS = {key: unit for key, (unit, _) in PARAM_UNITS["plant"].items()}
#: Standard error small enough, whatever the value, to identify the small terms of eq. (1b) [their unit]:
#: a damping of 0.01 Nm s/rad or a friction of 5 N changes the shaft's torque balance by a few mNm.
ABSOLUTE_SE = {"d_m": 0.01, "F_c": 5.0}
#: The equations ``IdentifySettings.instruments`` fits by instrumental variables: eq. (13), whose regressors, two
#: velocities, carry sensor noise that biases least squares low; eq. (1b)'s friction regressor, the sign of a
#: velocity, has no good lagged instrument (docs/identification.md).
INSTRUMENTED = frozenset({"13"})
#: The 95 % two-sided quantile of the normal distribution.
Z95 = 1.959963984540054


@dataclass(frozen=True, kw_only=True)
class ParameterEstimate:
    """One plant parameter after identification.

    Attributes
    ----------
    key : str
        The ``[plant]`` key.
    value : float
        The value written (identified, fixed, or kept from the start).
    start : float
        The start value (``--params`` or the preset).
    status : {'identified', 'fixed', 'kept', 'follows eq. (2)'}
        What happened to it.
    stderr : float or None
        Standard error of an identified value [its unit].
    equation : str or None
        The equation it comes from (``13``, ``1b``, ``1a``).
    note : str
        Why it was kept, or where it was identified.
    """

    key: str
    value: float
    start: float
    status: str
    stderr: float | None = None
    equation: str | None = None
    note: str = ""

    @property
    def interval(self) -> tuple[float, float] | None:
        """The 95 % interval of an identified value."""
        if self.stderr is None:
            return None
        return self.value - Z95 * self.stderr, self.value + Z95 * self.stderr

    def to_dict(self) -> dict:
        """JSON-ready form."""
        iv = self.interval
        return {"key": self.key, "unit": UNITS[self.key], "value": self.value, "start": self.start,
                "status": self.status, "stderr": self.stderr, "ci95": list(iv) if iv else None,
                "equation": self.equation, "note": self.note}  # fmt: skip


@dataclass(frozen=True, kw_only=True, eq=False)
class IdentifyResult:
    """The identified plant, how each equation fitted, and the calibration file's other values.

    Attributes
    ----------
    params : Params
        The start parameters with the identified plant values, the inputs'
        offsets and delays (``[sensors.<channel>]``), the sensor noise levels,
        and (``write_bounds`` only) the bounds ``L1``, ``L2`` measured with them.
    parameters : dict of str to ParameterEstimate
        Per plant key of :data:`~epslog.identify.settings.IDENTIFIABLE`.
    equations : dict of str to EquationFit
        Per equation fitted.
    warnings : list of str
        One line each: what could not be identified and why.
    notes : dict of str to str
        Comment per ``[observer]``, ``[kalman]`` and ``[sensors.<channel>]``
        key written (``table.key``, ``sensors.<channel>.key``).
    logs : tuple of str
        The logs.
    settings : IdentifySettings
        How they were fitted.
    """

    params: Params
    parameters: dict[str, ParameterEstimate]
    equations: dict[str, EquationFit]
    warnings: list[str]
    notes: dict[str, str]
    logs: tuple[str, ...]
    settings: IdentifySettings

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "logs": list(self.logs),
            "parameters": {k: p.to_dict() for k, p in self.parameters.items()},
            "equations": {k: e.to_dict() for k, e in self.equations.items()},
            "warnings": self.warnings,
            "params": self.params.to_dict(),
            "settings": {"hands_off": [w.label for w in self.settings.hands_off], "fix": dict(self.settings.fix),
                         "deriv_window": self.settings.deriv_window, "deriv_order": self.settings.deriv_order,
                         "friction": self.settings.friction, "max_rel_se": self.settings.max_rel_se,
                         "max_condition": self.settings.max_condition, "write_bounds": self.settings.write_bounds,
                         "max_delay": self.settings.max_delay,
                         "instruments": self.settings.instruments},
            "sensors": {c: s.to_dict() for c, s in self.params.sensors.items()},
        }  # fmt: skip

    def to_toml(self) -> str:
        """The calibration as a parameter file, a comment beside each value saying where it comes from."""
        lines = [f"# epslog parameters identified from {', '.join(self.logs)}",
                 "# (epslog identify; each comment says where its value comes from)",
                 'preset = "none"', "", "[plant]"]  # fmt: skip
        plant = self.params.plant
        for key in ("J_s", "d_s", "d_m", "k_s", "r_t", "r_m"):
            lines.append(self._plant_line(key, getattr(plant, key)))
        if plant.J_t_from_parts:
            note = self.parameters["J_t"].note
            lines.append(f"# J_t = {plant.J_t!r} by eq. (2) of I_c, I_m and m: {note}")
            lines.extend(f"{key} = {getattr(plant, key)!r}" for key in ("I_c", "I_m", "m"))
        else:
            lines.append(self._plant_line("J_t", plant.J_t))
        lines.append(self._plant_line("F_c", plant.F_c))
        for table, values in self.params.to_dict().items():
            if table == "plant":
                continue  # written above, with where each value comes from
            if table == "sensors":
                lines += self._sensor_lines(values)
                continue
            lines += ["", f"[{table}]"]
            for key, value in values.items():
                kept = "kept from the start parameters" + (" (the simulator's tyre)" if table == "tyre" else "")
                note = self.notes.get(f"{table}.{key}", kept)
                lines.append(f"{key} = {value!r}  # {note}")
        if "kalman.driver_torque_q" not in self.notes:
            lines.append("# driver_torque_q and rack_force_q are left out: they describe the manoeuvre, not the")
            lines.append("# testbed, and are fitted on each log (docs/kalman.md)")
        return "\n".join(lines) + "\n"

    def _sensor_lines(self, tables: Mapping[str, Mapping[str, float]]) -> list[str]:
        """The ``[sensors.<channel>]`` tables, each key with where its value comes from."""
        lines = []
        for channel, values in tables.items():
            lines += ["", f"[sensors.{channel}]"]
            for key, value in values.items():
                note = self.notes.get(f"sensors.{channel}.{key}", "kept from the start parameters")
                lines.append(f"{key} = {value!r}  # {note}")
        return lines

    def _plant_line(self, key: str, value: float) -> str:
        p = self.parameters[key]
        return f"{key} = {value!r}  # [{UNITS[key]}] {p.note}"

    def sensor_lines(self) -> list[str]:
        """One line per input found on time, and per input whose offset, delay or differencing was found: the
        value and where it comes from."""
        out = [f"{key.split('.')[1]}: {note}" for key, note in self.notes.items() if key.endswith(".on_time")]
        for channel, sensor in self.params.sensors.items():
            for key in ("offset", "delay", "window"):
                note = self.notes.get(f"sensors.{channel}.{key}")
                if note is not None:
                    value = getattr(sensor, key)
                    if key == "window":
                        out.append(f"{channel}: differenced from a {math.degrees(sensor.angle_resolution):.4g} deg "
                                   f"angle over {1e3 * value:.3g} ms ({note.split('] ', 1)[-1]})")  # fmt: skip
                        continue
                    shown = f"{1e3 * value:.3g} ms" if key == "delay" else f"{value:.4g} {UNITS_LOG[channel]}"
                    out.append(f"{channel}: {key} {shown} ({note.split('] ', 1)[-1]})")
        return out

    def format(self) -> str:
        """The text summary the command line prints: each parameter, then each equation, then the sensors."""
        out = [f"{'parameter':<10} {'value':>12} {'95 % interval':>27} {'start':>12}  status"]
        for p in self.parameters.values():
            iv = p.interval
            ci = f"[{iv[0]:.6g}, {iv[1]:.6g}]" if iv else "-"
            out.append(f"{p.key:<10} {p.value:>12.6g} {ci:>27} {p.start:>12.6g}  {p.status} "
                       f"({UNITS[p.key]}{', eq. (' + p.equation + ')' if p.equation else ''})")  # fmt: skip
        out.append("")
        out.append(f"{'equation':<10} {'R^2':>10} {'residual RMS':>16} {'samples':>9} {'condition':>10}")
        for e in self.equations.values():
            out.append(f"eq. ({e.equation})".ljust(10) + f" {e.r2:>10.6f} {e.residual_rms:>10.4g} "
                       f"{RESIDUAL_UNITS[e.equation]:<5} {e.samples:>9d} {e.condition:>10.3g}")  # fmt: skip
        lines = self.sensor_lines()
        if lines:
            out += ["", "sensors:", *(f"  {line}" for line in lines)]
        return "\n".join(out)


# --- the inputs' delays ------------------------------------------------------------------------

#: The input whose delay each equation tells, with the other terms as its clock (docs/sensors.md).
DELAYED = {"13": "wheel_velocity", "1b": "motor_torque"}


def _shifted(p: Prepared, channel: str, shift: float) -> Prepared:
    """``p`` with ``channel``'s filtered signal and derivative read ``shift`` samples later (``x[i + shift]``,
    by the cubic through the four samples around, held at the ends: :func:`~epslog.references.sensors.read_between`):
    the channel taken as that many samples late.

    The filter is linear and shift-invariant, so that is the filtered signal of the channel moved.
    """
    from ..references.sensors import read_between

    n = len(p.log)
    at = np.arange(n) + shift
    cache = dict(p.cache)
    for kind in ("s", "d"):
        x = p.s(channel) if kind == "s" else p.d(channel)
        cache[(kind, channel)] = x[np.clip(at.astype(np.int64), 0, n - 1)] if float(shift).is_integer() else \
            read_between(x, at)  # fmt: skip
    return replace(p, cache=cache)


def _trimmed(rows: Rows, k: int) -> Rows:
    """``rows`` without the ``k`` first and last samples of each log (where a shift read past the ends)."""
    out = Rows(logs=list(rows.logs), blocks=list(rows.blocks), windows=list(rows.windows))
    out.y = [y[k:-k] for y in rows.y]
    out.columns = {key: [x[k:-k] for x in xs] for key, xs in rows.columns.items()}
    out.sizes = [y.size for y in out.y]
    return out


def _delay_search(eq: str, preps: Sequence[Prepared], build, settings: IdentifySettings) -> tuple[float, str]:
    """The shift [samples] of the input of ``eq`` (:data:`DELAYED`) that fits it best, or ``(nan, why)``.

    Each candidate, ``-K .. K`` samples, is a fit of the equation with the
    input shifted (the same samples, ``K`` trimmed at each log's ends); the
    least residual sum of squares, refined by the parabola through it and the
    fits a quarter of a candidate either side, gives the shift.
    """
    from ..references.sensors import delay_shifts, delay_substeps

    step = float(np.median([np.median(np.diff(p.log.time)) for p in preps]))
    K = delay_shifts(step, min(p.window for p in preps), settings.max_delay)
    sub = delay_substeps(step)  # a coarse log's (a CAN message's) sample interval split into candidates
    rss = []
    for j in range(-K * sub, K * sub + 1):
        try:
            rss.append(_shift_rss(eq, preps, build, settings, j / sub, K))
        except DataError as exc:
            return math.nan, str(exc)
    j = int(np.argmin(rss))
    if j in (0, 2 * K * sub):
        return math.nan, f"beyond the {1e3 * K * step:g} ms searched ({EQUATIONS[eq][0]} fits best at its edge)"
    # The residual is quadratic in the shift only near its least: with the plant's terms free, the curve over
    # whole candidates is lopsided, and the parabola through them puts an ideal log's wheel velocity 0.28
    # samples late. So the vertex comes from the parabola through the best candidate and a quarter of a
    # candidate either side of it.
    h = 0.25
    centre = (j - K * sub) / sub
    a, c = (_shift_rss(eq, preps, build, settings, centre + d / sub, K) for d in (-h, h))
    b = rss[j]
    curve = a - 2.0 * b + c
    return centre + (h * 0.5 * (a - c) / curve / sub if curve > 0 else 0.0), ""


def _shift_rss(eq: str, preps: Sequence[Prepared], build, settings: IdentifySettings, shift: float, K: int) -> float:
    """The residual sum of squares of ``eq`` fitted with its input :data:`DELAYED` moved ``shift`` samples."""
    rows = _trimmed(build([_shifted(p, DELAYED[eq], shift) for p in preps]), K + 1)
    sol = solve(eq, rows, settings)
    return sol.fit.residual_rms**2 * sol.fit.samples


def _with_delay(eq: str, usable: list[Prepared], preps: list[Prepared], build, settings: IdentifySettings,
                shifts: dict, rows: Rows) -> tuple[list[Prepared], Rows]:  # fmt: skip
    """The logs of ``eq`` with its input moved by the shift that fits best (``preps`` too, in place, so that the
    equations after it see it moved), and their rows; the shift, or why there is none, in ``shifts[eq]``."""
    from ..references.sensors import ON_TIME, hold_time

    shifts[eq] = _delay_search(eq, usable, build, settings)
    shift = shifts[eq][0]
    step = float(np.median([np.median(np.diff(p.log.time)) for p in usable]))
    hold = hold_time(DELAYED[eq], step) / step
    # within a quarter sample of none, the logs are taken as on time: a spurious shift of the wheel velocity
    # against the motor velocity in eq. (13) would move k_s (a sample moves it by a tenth)
    if not math.isfinite(shift) or abs(shift + hold) < ON_TIME:
        return usable, rows
    moved = {id(p): _shifted(p, DELAYED[eq], shifts[eq][0]) for p in usable}
    preps[:] = [moved.get(id(p), p) for p in preps]
    usable = [moved[id(p)] for p in usable]
    return usable, build(usable)


# --- the three equations ---------------------------------------------------------------------


def _torsion_rows(preps: Sequence[Prepared], fixed: Mapping[str, float]) -> Rows:
    """Eq. (13): ``dy2/dt = k_s omega_s - (k_s / r_m) omega_m``, with what is fixed moved to the left."""
    rows = Rows()
    for p in preps:
        y = p.d("torsion_bar_torque").copy()
        ws, wm = p.s("wheel_velocity"), p.s("motor_velocity")
        cols = {}
        if "k_s" in fixed and "r_m" in fixed:
            continue
        if "r_m" in fixed:
            cols["k_s"] = ws - wm / fixed["r_m"]
        elif "k_s" in fixed:
            y -= fixed["k_s"] * ws
            cols["k_s/r_m"] = -wm
        else:
            cols["k_s"] = ws
            cols["k_s/r_m"] = -wm
        rows.add(p.name, y, cols, p.window)
    return rows


def _torsion_params(sol: Solution, fixed: Mapping[str, float]) -> dict[str, tuple[float, float]]:
    """``{key: (value, stderr)}`` of eq. (13)'s coefficients (delta method for ``r_m``)."""
    c, cov = sol.coef, sol.cov
    idx = {k: i for i, k in enumerate(sol.names)}
    out = {}
    if "k_s" in c:
        out["k_s"] = (c["k_s"], math.sqrt(cov[idx["k_s"], idx["k_s"]]))
    if "k_s/r_m" in c:
        b = c["k_s/r_m"]
        k = c.get("k_s", fixed.get("k_s"))
        grad = np.zeros(len(sol.names))
        grad[idx["k_s/r_m"]] = -k / b**2
        if "k_s" in idx:
            grad[idx["k_s"]] = 1.0 / b
        out["r_m"] = (k / b, math.sqrt(float(grad @ cov @ grad)))
    return out


def _split_fixed(y: np.ndarray, terms: Mapping[str, np.ndarray], fixed: Mapping[str, float]):
    """Move the terms of fixed parameters to the regressand: ``(y - sum fixed * x, {free name: x})``."""
    cols = {}
    for name, x in terms.items():
        if name in fixed:
            y = y - fixed[name] * x
        else:
            cols[name] = x
    return y, cols


def _shaft_rows(preps: Sequence[Prepared], fixed: Mapping[str, float], r_m: float, friction: bool) -> Rows:
    """Eq. (1b) as ``y2 + r_m T_m = J_t a_t + d_m omega_t + r_t F + (r_t F_c) tanh(omega_t / v_c)``."""
    rows = Rows()
    for p in preps:
        y = p.s("torsion_bar_torque") + r_m * p.s("motor_torque")
        om = p.s("motor_velocity") / r_m
        # the friction term passes the filter like every other term: smoothed after the sign is taken
        h = p.smooth(p.friction_sign(r_m))
        y, cols = _split_fixed(y, {"J_t": p.d("motor_velocity") / r_m, "d_m": om}, fixed)
        F = p.s("rack_force")
        fit_friction = friction or "F_c" in fixed
        F_c = fixed.get("F_c")
        if "r_t" in fixed:
            y = y - fixed["r_t"] * (F + (F_c or 0.0) * h)
            if fit_friction and F_c is None:
                cols["F_c"] = fixed["r_t"] * h
        elif F_c is not None or not fit_friction:
            cols["r_t"] = F + (F_c or 0.0) * h
        else:
            cols["r_t"] = F
            cols["r_t*F_c"] = h
        if not cols:
            continue
        rows.add(p.name, y, cols, p.window)
    return rows


def _shaft_params(sol: Solution, fixed: Mapping[str, float]) -> dict[str, tuple[float, float]]:
    c, cov = sol.coef, sol.cov
    idx = {k: i for i, k in enumerate(sol.names)}
    out = {k: (c[k], math.sqrt(cov[idx[k], idx[k]])) for k in ("J_t", "d_m", "r_t", "F_c") if k in c}
    if "r_t*F_c" in c:
        q, r = c["r_t*F_c"], c["r_t"]
        grad = np.zeros(len(sol.names))
        grad[idx["r_t*F_c"]] = 1.0 / r
        grad[idx["r_t"]] = -q / r**2
        out["F_c"] = (q / r, math.sqrt(float(grad @ cov @ grad)))
    return out


def _wheel_rows(preps: Sequence[Prepared], fixed: Mapping[str, float],
                windows: Mapping[str, Sequence[tuple[int, int]]]) -> Rows:
    """Eq. (1a) as ``T_d - y2 = J_s a_s + d_s omega_s``: the whole log with a driver torque, else the windows."""
    rows = Rows()
    for p in preps:
        if "driver_torque" in p.log:
            sel = slice(None)
            y = p.s("driver_torque") - p.s("torsion_bar_torque")
        elif windows.get(p.name):
            sel = np.concatenate([np.arange(a, b) for a, b in windows[p.name]])
            y = -p.s("torsion_bar_torque")[sel]
        else:
            continue
        y, cols = _split_fixed(y, {"J_s": p.d("wheel_velocity")[sel], "d_s": p.s("wheel_velocity")[sel]}, fixed)
        if cols:
            rows.add(p.name, y, cols, p.window)
    return rows


def _plain_params(sol: Solution, keys: Sequence[str]) -> dict[str, tuple[float, float]]:
    idx = {k: i for i, k in enumerate(sol.names)}
    return {k: (sol.coef[k], math.sqrt(sol.cov[idx[k], idx[k]])) for k in keys if k in sol.coef}


# --- the whole identification ----------------------------------------------------------------


def identify(
    logs: Sequence[Log],
    params: Params,
    *,
    settings: IdentifySettings | None = None,
    names: Sequence[str] | None = None,
) -> IdentifyResult:
    """Fit the plant parameters the logs make identifiable (see the module docstring).

    Parameters
    ----------
    logs : sequence of Log
        Calibration logs of one testbed, fitted jointly.
    params : Params
        The start values: what the logs cannot identify is kept from them.
    settings : IdentifySettings, optional
        Release windows, fixed values, filter, limits (the defaults if not given).
    names : sequence of str, optional
        The logs' names (paths), for the messages and ``--hands-off LOG:...``,
        no two alike; by default the logs' sources, a repeated one numbered.

    Returns
    -------
    IdentifyResult

    Raises
    ------
    DataError
        No equation can be fitted (the channels or the excitation are
        missing), or a release window lies outside its log.
    OptionError
        A name given twice, or not one per log.
    """
    from ..references.sensors import applied_delays

    settings = settings if settings is not None else IdentifySettings()
    if not logs:
        raise EpslogError("no log to identify the plant from")
    names = _log_names(logs, names)
    preps = [prepare(log, name, window_s=settings.deriv_window, polyorder=settings.deriv_order)
             for log, name in zip(logs, names)]
    windows = _release_windows(preps, settings.hands_off)
    fit = _Fitter(preps=preps, settings=settings, fixed=dict(settings.fix), warnings=_unused_windows(preps, windows),
                  encoder=_encoder(logs), read_delays=[applied_delays(log) for log in logs])  # fmt: skip
    fixed, found, start = fit.fixed, fit.found, params.plant
    fit.run("13", lambda ps: _torsion_rows(ps, fixed), lambda s: _torsion_params(s, fixed))
    r_m = fixed.get("r_m", found["r_m"][0] if _accepted("r_m", found.get("r_m"), settings) else start.r_m)
    fit.run("1b", lambda ps: _shaft_rows(ps, fixed, r_m, settings.friction), lambda s: _shaft_params(s, fixed))
    fit.run("1a", lambda ps: _wheel_rows(ps, fixed, windows), lambda s: _plain_params(s, ("J_s", "d_s")))
    equations, warnings = fit.equations, fit.warnings
    if not equations:
        raise DataError("no plant parameter can be identified: " + "; ".join(sorted(set(fit.reasons.values()))))
    estimates = _estimates(start, fixed, found, fit.reasons, settings, warnings, equations)
    tuned, notes = _calibration(logs, names, _with_estimates(params, estimates), write_bounds=settings.write_bounds)
    tuned, sensor_notes = _sensors(tuned, logs, preps, equations, fit.shifts, warnings, fit.encoder)
    return IdentifyResult(params=tuned, parameters=estimates, equations=equations, warnings=warnings,
                          notes={**notes, **sensor_notes}, logs=tuple(names), settings=settings)  # fmt: skip


def _check_distinct(names: Sequence[str]) -> None:
    """Raise :class:`OptionError` for a log name given twice."""
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise OptionError(f"{twice[0]}: given twice; each log is identified once")


def _log_names(logs: Sequence[Log], names: Sequence[str] | None) -> list[str]:
    """The logs' names, one each and no two alike (they key each log's offsets and its ``--hands-off LOG:``
    windows): those given, or the logs' sources, a repeated one numbered (``simulated 'paper' (2)``).

    Raises
    ------
    OptionError
        ``names`` not one per log, or a name given twice (the same log twice).
    """
    if names is not None:
        names = [str(n) for n in names]
        if len(names) != len(logs):
            raise OptionError(f"{len(names)} names for {len(logs)} logs: give one name per log")
        _check_distinct(names)
        return names
    out: list[str] = []
    for log in logs:
        k = sum(1 for log_before in logs[: len(out)] if log_before.source == log.source)
        out.append(log.source if k == 0 else f"{log.source} ({k + 1})")
    return out


@dataclass(kw_only=True, eq=False)
class _Fitter:
    """The equations fitted one after the other on the logs (``preps``, their inputs moved by the delays found),
    and what they found."""

    preps: list[Prepared]
    settings: IdentifySettings
    fixed: dict[str, float]
    warnings: list[str]
    encoder: tuple[float, float] | None
    read_delays: list[dict[str, float]]
    found: dict[str, tuple[float, float, str]] = field(default_factory=dict)
    equations: dict[str, EquationFit] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)
    shifts: dict[str, tuple[float, str]] = field(default_factory=dict)

    def run(self, eq: str, build: Callable[[Sequence[Prepared]], Rows], extract) -> None:
        """Fit ``eq`` on the logs that have its channels, its parameters into :attr:`found` (or why not)."""
        label, keys, channels = EQUATIONS[eq]
        free = [k for k in keys if k not in self.fixed and (k != "F_c" or self.settings.friction)]
        if not free:
            return
        usable = _usable(self.preps, label, channels, free, self.warnings)
        rows = build(usable) if usable else Rows()
        if not rows.y:
            why = _why_not(eq, usable, channels)
            self.reasons.update({k: why for k in free})
            self.warnings.append(f"{why}: {', '.join(free)} kept from the start")
            return
        before = usable
        if eq in DELAYED:  # the input's delay first: the plant is fitted with the input where it fits best
            usable, rows = _with_delay(eq, usable, self.preps, build, self.settings, self.shifts, rows)
        if eq in INSTRUMENTED and self.settings.instruments:
            rows = instrumented(self._differenced(eq, before, build, rows))
        try:
            sol = solve(eq, rows, self.settings)
        except DataError as exc:
            self.reasons.update({k: str(exc) for k in free})
            self.warnings.append(str(exc) + f"; {', '.join(free)} kept")
            return
        self.equations[eq] = sol.fit
        for key, (value, se) in extract(sol).items():
            self.found[key] = (value, se, eq)

    def _differenced(self, eq: str, before: list[Prepared], build, rows: Rows) -> Rows:
        """Eq. (13)'s rows with the torque and the motor velocity averaged over the window a wheel velocity
        differenced from an angle is averaged over (:func:`_as_differenced`), the wheel velocity as in the file;
        ``rows`` where the logs' wheel velocity is no such one, or lags by more than the differencing does."""
        shift = self.shifts.get(eq, (math.nan, ""))[0]
        if eq != "13" or self.encoder is None or not math.isfinite(shift) or any(
                d.get("wheel_velocity", 0.0) for d in self.read_delays):  # fmt: skip
            return rows
        step = float(np.median([np.median(np.diff(p.log.time)) for p in before]))
        if not _differencing_lag(shift * step, self.encoder, step):
            return rows
        return build([_as_differenced(p, self.encoder[1]) for p in before])


def _differencing_lag(total: float, encoder: tuple[float, float] | None, step: float) -> bool:
    """Whether a wheel velocity lagging the other inputs by ``total`` [s] lags by its differencing alone: by half
    the window of ``encoder`` (:func:`_encoder`), within half a millisecond or half a sample ``step`` [s]."""
    from ..references.sensors import lags_by_half_window

    return encoder is not None and lags_by_half_window(total, encoder[1], step)


def _as_differenced(p: Prepared, window: float) -> Prepared:
    """``p`` with the torque and the motor velocity as a velocity differenced from an angle over ``window`` [s]
    sees its own: the torque's rate its difference over the window (the window's mean of its derivative), the
    motor velocity its mean over the window (trapezoidal), both ending at each sample.

    The wheel velocity so differenced is the mean of the true one over the
    window, a filter on it alone, which lags it by half the window and
    attenuates it at the column's resonance (0.2 % over 4 ms); the same mean
    on the other terms of eq. (13) keeps the equation exact.
    """
    n = len(p.log)
    step = float(np.median(np.diff(p.log.time)))
    k = max(1, round(window / step))
    index = np.arange(n)

    def earlier(x: np.ndarray, j: int) -> np.ndarray:  # x j samples before, the first sample before the log
        return x[np.maximum(index - j, 0)]

    y2, wm = p.s("torsion_bar_torque"), p.s("motor_velocity")
    mean = 0.5 * (wm + earlier(wm, k))
    for j in range(1, k):
        mean += earlier(wm, j)
    cache = dict(p.cache)
    cache[("d", "torsion_bar_torque")] = (y2 - earlier(y2, k)) / (k * step)
    cache[("s", "motor_velocity")] = mean / k
    return replace(p, cache=cache)


def _unused_windows(preps: Sequence[Prepared], windows: Mapping[str, Sequence[tuple[int, int]]]) -> list[str]:
    """A warning for each log whose --hands-off windows eq. (1a) does not use: it has a measured driver torque."""
    return [f"{p.name}: --hands-off windows not used: eq. (1a) is fitted over the whole log with its driver_torque "
            "channel (the measured T_d)" for p in preps if windows.get(p.name) and "driver_torque" in p.log]


def _usable(preps: Sequence[Prepared], label: str, channels: Sequence[str], free: Sequence[str],
            warnings: list[str]) -> list[Prepared]:  # fmt: skip
    """The logs that have the equation's channels (a warning for each of the others)."""
    for p in preps:
        lacking = [c for c in channels if c not in p.log]
        if lacking:
            warnings.append(f"{p.name}: no {', '.join(lacking)}: {label} ({', '.join(free)}) left out for it")
    return [p for p in preps if all(c in p.log for c in channels)]


def _with_estimates(params: Params, estimates: dict[str, ParameterEstimate]) -> Params:
    """``params`` with the identified and fixed values; a kept ``J_t`` follows eq. (2) with the new gear, if so."""
    changes = {k: e.value for k, e in estimates.items() if e.status != "kept"}
    out = with_plant(params, **changes) if changes else params
    kept = estimates["J_t"]
    if kept.status == "kept" and out.plant.J_t != kept.value:
        estimates["J_t"] = replace(kept, value=out.plant.J_t, status="follows eq. (2)",
                                   note=kept.note + "; eq. (2) of the start's I_c, I_m, m with the identified gear")
    return out


def _why_not(eq: str, usable: Sequence[Prepared], channels: Sequence[str]) -> str:
    label = EQUATIONS[eq][0]
    if not usable:
        return f"{label} needs {', '.join(channels)}"
    if eq == "1a":
        return f"{label} needs a driver_torque channel (a steering robot) or --hands-off windows (release tests)"
    return f"{label}: nothing left to fit"


def _accepted(key: str, found: tuple[float, float, str] | None, settings: IdentifySettings) -> bool:
    """Whether a fitted value is known well enough to replace the start value."""
    if found is None:
        return False
    value, se, _ = found
    if not (math.isfinite(se) and (value > 0 or (key == "F_c" and value >= 0))):
        return False
    return se <= settings.max_rel_se * abs(value) or se <= ABSOLUTE_SE.get(key, 0.0)


def _estimates(start, fixed, found, reasons, settings, warnings, equations) -> dict[str, ParameterEstimate]:
    from .settings import IDENTIFIABLE

    out = {}
    for key in IDENTIFIABLE:
        s = float(getattr(start, key))
        if key in fixed:
            out[key] = ParameterEstimate(key=key, value=fixed[key], start=s, status="fixed", note="fixed (--fix)")
            continue
        if key in found:
            value, se, eq = found[key]
            label = EQUATIONS[eq][0]
            if _accepted(key, found[key], settings):
                lo, hi, n_logs = value - Z95 * se, value + Z95 * se, len(equations[eq].logs)
                note = (f"identified from {label} on {n_logs} log{'s' if n_logs > 1 else ''}: "
                        f"95 % interval [{lo:.6g}, {hi:.6g}]")  # fmt: skip
                out[key] = ParameterEstimate(key=key, value=value, start=s, status="identified", stderr=se,
                                             equation=eq, note=note)  # fmt: skip
                continue
            why = (f"{label} gives {value:.6g} +- {se:.3g} (standard error above {settings.max_rel_se:g} of the "
                   "value" + (f" and above {ABSOLUTE_SE[key]:g}" if key in ABSOLUTE_SE else "")
                   + "): too little excitation")  # fmt: skip
            warnings.append(f"{key}: {why}; start value {s:.6g} kept")
        else:
            why = reasons.get(key, "not fitted (--no-friction)" if key == "F_c" else "not fitted")
        out[key] = ParameterEstimate(key=key, value=s, start=s, status="kept", note=f"kept from the start: {why}")
    return out


def _release_windows(preps: Sequence[Prepared], hands_off: Sequence[HandsOff]) -> dict[str, list[tuple[int, int]]]:
    """Per log, the sample ranges of its release windows, shortened by half a filter window at each end.

    Raises
    ------
    DataError
        A window outside its log, a window naming no log given, or one too
        short for the filter.
    """
    out: dict[str, list[tuple[int, int]]] = {p.name: [] for p in preps}
    for w in hands_off:
        targets = [p for p in preps if w.log is None or w.log in (p.name, Path(p.name).name)]
        if not targets:
            raise OptionError(f"--hands-off {w.label}: no log named '{w.log}' "
                              f"(the logs are {', '.join(p.name for p in preps)})")  # fmt: skip
        for p in targets:
            t = p.log.time
            if w.start < t[0] or w.end > t[-1]:
                raise DataError(f"--hands-off {w.label} lies outside {p.name}, which spans "
                                f"{t[0]:g} to {t[-1]:g} s")  # fmt: skip
            a = int(np.searchsorted(t, w.start, side="left")) + p.window // 2
            b = int(np.searchsorted(t, w.end, side="right")) - p.window // 2
            if b - a < 2 * p.window:
                raise DataError(f"--hands-off {w.label}: too short in {p.name} for the {p.window}-sample filter")
            out[p.name].append((a, b))
    return out


#: An intercept smaller than this many standard errors is no measured offset (for the wheel velocity, whose
#: sensor, an angle differenced, rarely has one).
OFFSET_SIGNIFICANCE = 3.0


def _log_offsets(equations: Mapping[str, EquationFit], plant) -> dict[str, dict[str, float]]:
    """Each input's offset on each log, from the equations' per-log intercepts (``docs/sensors.md``).

    With the motor velocity and the rack force sensor as the references
    (their offsets zero): eq. (13)'s intercept is ``-k_s`` times the wheel
    velocity's offset; eq. (1a)'s (hands off, or a measured driver torque)
    ``-(o_y2 + d_s o_s)``; eq. (1b)'s ``o_y2 + r_m o_Tm``.
    """
    out: dict[str, dict[str, float]] = {c: {} for c in REQUIRED}
    e13, e1a, e1b = (equations.get(k) for k in ("13", "1a", "1b"))
    if e13 is not None:
        for log, c in e13.offsets.items():
            out["wheel_velocity"][log] = -c / plant.k_s if abs(c) > OFFSET_SIGNIFICANCE * e13.offset_stderr[log] else 0.0
    if e1a is not None:
        for log, c in e1a.offsets.items():
            out["torsion_bar_torque"][log] = -c - plant.d_s * out["wheel_velocity"].get(log, 0.0)
    if e1b is not None:
        for log, c in e1b.offsets.items():
            if log in out["torsion_bar_torque"]:
                out["motor_torque"][log] = (c - out["torsion_bar_torque"][log]) / plant.r_m
    return out


def _sensors(params: Params, logs: Sequence[Log], preps: Sequence[Prepared], equations, shifts,
             warnings: list[str], encoder: tuple[float, float] | None) -> tuple[Params, dict[str, str]]:  # fmt: skip
    """The parameter set with the inputs' offsets and delays found on the logs, and the comment of each."""
    from ..params import SensorParams
    from ..references.sensors import ON_TIME, applied_delays, hold_time

    notes: dict[str, str] = {}
    sensors = dict(params.sensors)
    step = float(np.median([np.median(np.diff(p.log.time)) for p in preps]))
    for channel, per_log in _log_offsets(equations, params.plant).items():
        if not any(per_log.values()):
            continue
        value = float(np.mean(list(per_log.values())))
        each = ", ".join(f"{Path(k).name} {v:.4g}" for k, v in per_log.items())
        eq = {"wheel_velocity": "(13)", "torsion_bar_torque": "(1a)", "motor_torque": "(1b) and (1a)"}[channel]
        notes[f"sensors.{channel}.offset"] = (f"[{UNITS_LOG[channel]}] from the intercepts of eq. {eq}: "
                                              + (f"mean of the logs' {each}" if len(per_log) > 1 else each)
                                              + ("; --hands-off windows measure a log's own"
                                                 if channel == "torsion_bar_torque" else ""))  # fmt: skip
        sensors[channel] = replace(sensors.get(channel, SensorParams()), offset=value)
    if encoder is not None:
        a, w = encoder
        sensors["wheel_velocity"] = replace(sensors.get("wheel_velocity", SensorParams()), angle_resolution=a, window=w)
        notes["sensors.wheel_velocity.angle_resolution"] = (f"[rad] {math.degrees(a):.4g} deg: the wheel velocity is "
                                                            f"an angle of this step differenced over the window, "
                                                            f"found in its values on {len(logs)} log(s)")  # fmt: skip
        notes["sensors.wheel_velocity.window"] = f"[s] {round(w / step)} samples, found with the angle's step"
    for eq, (shift, why) in shifts.items():
        channel = DELAYED[eq]
        if not math.isfinite(shift):
            warnings.append(f"{channel}: delay not estimated: {why}")
            continue
        read = float(np.mean([applied_delays(log).get(channel, 0.0) for log in logs]))
        found = shift * step + hold_time(channel, step)
        total = read + found
        if abs(found) < ON_TIME * step:
            notes[f"sensors.{channel}.on_time"] = (f"on time against the other inputs (within "
                                                   f"{1e3 * abs(found):.2g} ms, {EQUATIONS[eq][0]}): no delay written")
            continue
        if channel == "wheel_velocity" and _differencing_lag(total, encoder, step):
            # the differencing's own lag: the Kalman methods measure the angle and undo it, and a delay in the
            # file would shift the angle they rebuild
            notes["sensors.wheel_velocity.window"] += (
                f"; the velocity lags the other inputs by {1e3 * total:.3g} ms, half the window, which the "
                f"Kalman methods undo: no delay written (the paper's observers gain from delay = {total:.4g})")
            continue
        notes[f"sensors.{channel}.delay"] = (f"[s] {channel} lags the other inputs by {1e3 * found:.3g} ms on these "
                                             f"logs ({EQUATIONS[eq][0]})" + (f", beyond the {1e3 * read:.3g} ms "
                                             "applied as they were read" if read else ""))  # fmt: skip
        sensors[channel] = replace(sensors.get(channel, SensorParams()), delay=total)
    return replace(params, sensors=sensors), notes


def _encoder(logs: Sequence[Log]) -> tuple[float, float] | None:
    """``(a, w)``: the angle step [rad] and window [s] the wheel velocity is differenced over, found in its
    values alike on every log (:func:`epslog.observers.kalman_noise.found_window`), else ``None``."""
    from ..numerics.differencing import nominal_step
    from ..observers.kalman_noise import found_window

    found = [found_window(np.asarray(log["wheel_velocity"], dtype=np.float64), sample_step=nominal_step([log.time]))
             for log in logs if "wheel_velocity" in log.channels]  # fmt: skip
    if not found or any(f is None for f in found):
        return None
    a, w = np.array([f[0] for f in found]), np.array([f[1] for f in found])
    if w.max() - w.min() > 0.1 * w.min() or a.max() - a.min() > 0.01 * a.min():  # the logs disagree
        return None
    return float(a.mean()), float(w.mean())


def _calibration(logs: Sequence[Log], names: Sequence[str], params: Params, *,
                 write_bounds: bool = False) -> tuple[Params, dict[str, str]]:  # fmt: skip
    """The sensor noise levels measured on the logs with the identified plant, and the bounds L1, L2: written
    with ``write_bounds``, else comments beside the start's (they describe the manoeuvres, not the testbed)."""

    from ..observers.kalman import resolve_noise
    from ..params import with_kalman
    from ..references.bounds import estimate_bounds

    notes: dict[str, str] = {}
    try:
        b = estimate_bounds(logs, params)
        for key, measured in (("L1", b.L1_measured), ("L2", b.L2_measured)):
            if write_bounds:
                notes[f"observer.{key}"] = (f"measured {measured:.6g} on these logs, times the margin {b.margin:g} "
                                            "(--bounds, as epslog tune --bounds)")  # fmt: skip
            else:
                notes[f"observer.{key}"] = (f"kept from the start; these logs' manoeuvres measure {measured:.6g}, "
                                            f"{margin_text(b, key)} (identify --bounds writes it; epslog tune "
                                            "--bounds sets it for a log)")  # fmt: skip
        if write_bounds:
            params = b.params
    except EpslogError as exc:
        notes["observer.L1"] = notes["observer.L2"] = f"kept from the start: {exc}"
    levels: dict[str, list[float]] = {}
    probe = with_kalman(params, driver_torque_q=1.0, rack_force_q=1.0)
    for log, name in zip(logs, names):
        try:
            noise = resolve_noise(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                                  probe, restarts=log.restarts, source=name)  # fmt: skip
        except EpslogError:
            continue
        for key in noise.derived:
            levels.setdefault(key, []).append(getattr(noise, key))
    measured = {key: float(np.median(v)) for key, v in levels.items()}
    if measured:
        params = replace(params, kalman=replace(params.kalman, **measured))
        for key in measured:
            notes[f"kalman.{key}"] = f"measured on these logs (median of {len(levels[key])})"
    return params, notes


def margin_text(b, key: str) -> str:
    """``x margin 1.5 = 75`` of a bound of a :class:`~epslog.references.bounds.BoundsEstimate`."""
    return f"x margin {b.margin:g} = {getattr(b, key):.6g}"


def identify_files(
    paths: Sequence[str | Path],
    *,
    params: Params | str | Path | None = None,
    settings: IdentifySettings | None = None,
    read=None,
    output: str | Path | None = None,
    json_path: str | Path | None = None,
) -> IdentifyResult:
    """Read the logs, identify the plant, write the parameter file (and its JSON summary).

    Parameters
    ----------
    paths : sequence of str or Path
        The calibration logs.
    params : Params or path, optional
        Start values (a parameter file over the preset).
    settings : IdentifySettings, optional
        See :func:`identify`.
    read : ReadOptions, optional
        How to read the logs.
    output : str or Path, optional
        The parameter file to write (TOML), atomically and never over a log.
    json_path : str or Path, optional
        The result in JSON form (``-`` for standard output is the caller's).
    """
    from ..files import atomic_paths, write_json, write_text
    from ..io import read_log
    from ..io.inputs import check_command_outputs

    if output is not None and Path(output).suffix.lower() != ".toml":
        raise OptionError(f"{output}: the parameter file identify writes is TOML and must end in .toml "
                          "(--json FILE writes the result as JSON)")  # fmt: skip
    check_command_outputs((output, json_path), logs=paths, params=params, read=read)  # before any log is read
    params = params if isinstance(params, Params) else load_params(params)
    names = [str(p) for p in paths]
    _check_distinct(names)  # before any log is read
    logs = [read_log(p, read) for p in paths]
    result = identify(logs, params, settings=settings, names=names)
    outs = [out for out in (output, json_path) if out is not None]
    with atomic_paths(outs, inputs=paths) as tmps:  # both files, or neither
        into = dict(zip(outs, tmps))
        if output is not None:
            write_text(output, result.to_toml(), into=into[output])
        if json_path is not None:
            write_json(json_path, result.to_dict(), into=into[json_path])
    return result
