"""What a validation's numbers say is at fault: the parameters, a sensor, or the estimator.

Three findings make the verdict (:func:`diagnose`):

- each residual of eqs. (13) and (1b) against its limit
  (:data:`~epslog.references.residuals.RESIDUAL_LIMITS`): within it, the
  plant fits the log; beyond it, a sensor makes it where the quantisation
  of the equation's channels alone makes :data:`EXPLAINED` of it
  (:func:`~epslog.references.floors.quantisation_floors`; that channel is
  named), else the parameters do not fit the log where the equation's
  coefficients fitted freely to it would bring the residual to
  :data:`REFIT` of it (``EquationResidual.fitted``); where they would not,
  no parameters fit the log much better, and the sensors make the residual
  (a delay between the velocities, a slow rate: eq. (13) balances the
  small torsion rate against the difference of two large velocities);
- each estimate's RMSE against its reference: far off where it reaches
  :data:`FAR_OFF` of the reference's peak and :data:`BEYOND` times the
  error the residuals explain (an estimator on this plant with these
  inputs could not do better than the residual of (1b) over ``r_t`` for
  the rack force, that of (13) over ``k_s`` for the shaft velocity);
- each input's quantisation step against its spread
  (:attr:`~epslog.align.facts.ChannelFacts.resolution_share`).

The verdict is ``parameters`` where a residual is beyond its limit
unexplained (an estimate far off then follows from them), else
``estimator`` where an estimate is far off (the plant fits the log, so the
estimator failed on it: an input that looks suspect is named, a coarse
sensor first), else ``sensors`` where a residual is the sensors' doing,
else ``fits``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..align.facts import ChannelFacts
from ..log import REQUIRED, UNITS
from ..params import Params
from ..quantities import UNITS as QUANTITY_UNITS
from ..references.residuals import RESIDUAL_LIMITS, RESIDUAL_UNITS

#: A residual beyond its limit is the parameters' doing where the equation's coefficients fitted to the log bring
#: it to this share of it or less (a wrong k_s or r_m leaves a residual 6 to 100 times what the right ones leave;
#: a velocity 3 ms late against the other, or one held at a bus's 100 Hz, one that refitted coefficients only
#: bring to a third or a half) ...
REFIT = 0.25
#: ... and, where no fit is known, the sensors' where their quantisation alone makes this share of its RMS.
EXPLAINED = 0.5
#: An estimate is far off where its RMSE reaches this share of its reference's peak (a working estimator's is
#: a few percent) ...
FAR_OFF = 0.5
#: ... and this many times the error the residuals of (13) and (1b) explain.
BEYOND = 10.0
#: An input whose quantisation step is this share of its spread is a coarse sensor.
COARSE = 0.05
#: Inputs slower than this [Hz] are named where an estimator fails (the observers are tuned at 1 kHz).
SLOW_RATE = 500.0
#: The verdicts, from the worst news for the parameters down.
VERDICTS = ("parameters", "estimator", "sensors", "fits")
#: The parameters each equation holds, for the advice.
EQUATION_PARAMS = {"13": "k_s, r_m", "1b": "r_m, J_t, d_m, r_t, F_c"}


@dataclass(frozen=True, kw_only=True)
class EquationFinding:
    """What the residual of one equation says.

    Attributes
    ----------
    equation : str
        ``13`` or ``1b``.
    relative : float
        The residual's share of the equation's terms [-].
    limit : float
        Its limit [-].
    cause : str
        ``fits`` (within the limit), ``parameters`` or ``sensors`` (beyond it).
    floor : float
        The RMS residual the quantisation of the equation's channels alone makes [the residual's unit].
    channel : str or None
        The channel whose quantisation makes most of ``floor``.
    rms : float
        The residual's RMS [its unit].
    step : float or None
        That channel's quantisation step [its SI unit].
    fitted : float
        The residual's share of the terms with the equation's coefficients fitted to the log [-] (``nan``: not known).
    """

    equation: str
    relative: float
    limit: float
    cause: str
    floor: float
    channel: str | None
    rms: float
    step: float | None = None
    fitted: float = math.nan

    @property
    def unit(self) -> str:
        return RESIDUAL_UNITS[self.equation]

    def note(self) -> str:
        """What the residual's line adds after it: empty where it fits."""
        if self.cause == "parameters":
            return f": the parameters do not fit this log (those of eq. ({self.equation}): {EQUATION_PARAMS[self.equation]})"
        if self.cause != "sensors":
            return ""
        parts = []
        if math.isfinite(self.fitted):
            parts.append(f"no other values of {EQUATION_PARAMS[self.equation]} fit this log much better "
                         f"(fitted freely: {100 * self.fitted:.3g} %)")  # fmt: skip
        if self.channel is not None and self.floor >= EXPLAINED * self.rms:
            step = f" (step {self.step:.4g} {UNITS.get(self.channel, '')})" if self.step else ""
            parts.append(f"the quantisation of {self.channel}{step} makes up to {self.floor:.4g} {self.unit} of it")
        what = "a sensor's" if self.named else "the sensors' (their delays, rates, noise or steps)"
        return f": {'; '.join(parts)}: {what} doing, not the parameters'"

    @property
    def named(self) -> str | None:
        """The channel whose quantisation makes the residual, where it does."""
        return self.channel if self.channel is not None and self.floor >= EXPLAINED * self.rms else None

    def to_dict(self) -> dict:
        return {"equation": self.equation, "relative": _finite(self.relative), "fitted": _finite(self.fitted),
                "limit": self.limit, "cause": self.cause, "quantisation_floor": _finite(self.floor),
                "channel": self.named, "rms": _finite(self.rms)}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class FarOff:
    """An estimate far off its reference: its RMSE, the reference's peak and the error the residuals explain."""

    quantity: str
    rmse: float
    peak: float
    explained: float | None

    @property
    def unit(self) -> str:
        return QUANTITY_UNITS.get(self.quantity, "")

    def describe(self) -> str:
        """``rack_force RMSE 1904 N against a peak of 1420 N``."""
        return f"{self.quantity} RMSE {self.rmse:.4g} {self.unit} against a peak of {self.peak:.4g} {self.unit}"

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "rmse": self.rmse, "peak": self.peak,
                "explained": None if self.explained is None else _finite(self.explained)}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class Diagnosis:
    """The verdict of a validation (see the module docstring).

    Attributes
    ----------
    verdict : str
        One of :data:`VERDICTS`.
    message : str
        What it says, with what to do; empty for ``fits``.
    equations : dict of str to EquationFinding
        By equation.
    far_off : tuple of FarOff
        The estimates far off their references.
    suspect : str or None
        The input channel that looks suspect (a coarse sensor), where one does.
    """

    verdict: str
    message: str = ""
    equations: dict[str, EquationFinding] = field(default_factory=dict)
    far_off: tuple[FarOff, ...] = ()
    suspect: str | None = None

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "message": self.message, "suspect": self.suspect,
                "equations": {eq: f.to_dict() for eq, f in self.equations.items()},
                "far_off": [f.to_dict() for f in self.far_off]}  # fmt: skip


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def equation_findings(residuals: Mapping, floors: Mapping[str, Mapping[str, float]],
                      channels: Mapping[str, ChannelFacts]) -> dict[str, EquationFinding]:  # fmt: skip
    """Each residual's :class:`EquationFinding`, from the residuals (``EquationResidual``), their floors and the
    channels' facts."""
    out = {}
    for eq, r in residuals.items():
        parts = floors.get(eq, {})
        floor = math.sqrt(sum(v * v for v in parts.values()))
        channel = max(parts, key=parts.get) if parts else None
        limit = RESIDUAL_LIMITS[eq]
        fitted = getattr(r, "fitted", math.nan)
        if not r.relative > limit:
            cause = "fits"
        elif floor >= EXPLAINED * r.rms:  # a coarse regressor's noise also shrinks its fitted coefficient
            cause = "sensors"
        else:
            cause = "parameters" if not fitted > REFIT * r.relative else "sensors"
        channel = channel if floor > 0 else None
        step = channels[channel].resolution if channel in channels else None
        out[eq] = EquationFinding(equation=eq, relative=r.relative, limit=limit, cause=cause, floor=floor,
                                  channel=channel, rms=r.rms, step=step, fitted=fitted)  # fmt: skip
    return out


def explained_errors(residuals: Mapping, params: Params) -> dict[str, float]:
    """The estimate errors the residuals explain, by quantity: (1b) over ``r_t`` [N], (13) over ``k_s`` [rad/s]."""
    out = {}
    if "1b" in residuals and math.isfinite(residuals["1b"].rms):
        out["rack_force"] = residuals["1b"].rms / params.plant.r_t
    if "13" in residuals and math.isfinite(residuals["13"].rms):
        out["shaft_velocity"] = residuals["13"].rms / params.plant.k_s
    return out


def suspect_input(channels: Mapping[str, ChannelFacts], findings: Mapping[str, EquationFinding]) -> str | None:
    """The estimator's input that looks suspect: one whose quantisation makes a residual, else the coarsest."""
    for f in findings.values():
        if f.cause == "sensors" and f.named in REQUIRED:
            return f.named
    shares = {c: channels[c].resolution_share for c in REQUIRED if c in channels}
    shares = {c: s for c, s in shares.items() if s is not None and s >= COARSE}
    return max(shares, key=shares.get) if shares else None


def diagnose(*, quantities: Mapping, residuals: Mapping, channels: Mapping[str, ChannelFacts], params: Params,
             floors: Mapping[str, Mapping[str, float]], method: str | None = None) -> Diagnosis:  # fmt: skip
    """The :class:`Diagnosis` of a validation.

    Parameters
    ----------
    quantities : mapping of str to QuantityMetrics
        The metrics by quantity (``rmse`` and ``peak`` are read).
    residuals : mapping of str to EquationResidual
        The residuals of eqs. (13) and (1b) (``rms`` and ``relative``).
    channels : mapping of str to ChannelFacts
        What was measured of each input.
    params : Params
        The parameters in use.
    floors : mapping
        What the quantisation makes of each residual
        (:func:`~epslog.references.floors.quantisation_floors`).
    method : str, optional
        The estimator, for the message.
    """
    findings = equation_findings(residuals, floors, channels)
    explained = explained_errors(residuals, params)
    far = []
    for q, m in quantities.items():
        rmse, peak = float(m.rmse), float(m.peak)
        floor = explained.get(q)
        if math.isfinite(rmse) and peak > 0 and rmse >= FAR_OFF * peak and (floor is None or rmse >= BEYOND * floor):
            far.append(FarOff(quantity=q, rmse=rmse, peak=peak, explained=floor))
    causes = {f.cause for f in findings.values()}
    suspect = suspect_input(channels, findings) if far or "sensors" in causes else None
    verdict = "parameters" if "parameters" in causes else "estimator" if far else \
        "sensors" if "sensors" in causes else "fits"  # fmt: skip
    message = _message(verdict, findings, tuple(far), suspect, channels, method)
    return Diagnosis(verdict=verdict, message=message, equations=findings, far_off=tuple(far), suspect=suspect)


def _message(verdict: str, findings: Mapping[str, EquationFinding], far: tuple[FarOff, ...], suspect: str | None,
             channels: Mapping[str, ChannelFacts], method: str | None) -> str:  # fmt: skip
    """The verdict's sentence, with what to do."""
    off = "; ".join(f.describe() for f in far)
    if verdict == "parameters":
        bad = [f for f in findings.values() if f.cause == "parameters"]
        eqs = " and ".join(f"({f.equation}) {100 * f.relative:.3g} % (limit {100 * f.limit:.3g} %)" for f in bad)
        keys = ", ".join(dict.fromkeys(k.strip() for f in bad for k in EQUATION_PARAMS[f.equation].split(",")))
        return (f"the parameters do not fit this log: the residuals of eq. {eqs} of their terms"
                + (f", and the estimates are far off ({off})" if far else "")
                + f"; fit {keys} to the testbed's logs (epslog identify) or correct them in --params")
    if verdict == "estimator":
        made = [f"({f.equation})" for f in findings.values() if f.cause == "sensors"]
        notes = [f"the residual of eq. {' and '.join(made)} is the sensors' doing"] if made else []
        explained = [f"{f.explained:.3g} {f.unit} in {f.quantity}" for f in far if f.explained is not None]
        notes += [f"the residuals explain errors of {', '.join(explained)}"] if explained else []
        who = f"the estimator ({method})" if method else "the estimator"
        why = "the plant fits this log" + (f" ({'; '.join(notes)})" if notes else "")
        return f"{who} is at fault, not the plant: {off}, where {why}; {_suspect_advice(suspect, channels)}"
    if verdict == "sensors":
        f = next(f for f in findings.values() if f.cause == "sensors")
        what = (f"what the quantisation of {f.named} makes of it (step {_step(channels.get(f.named))})" if f.named
                else "the sensors' doing (their delays, rates, noise or steps): no other parameters fit the log "
                     "much better")  # fmt: skip
        return (f"the residual of eq. ({f.equation}) is {what}, not the parameters'; no estimate is far off its "
                "reference")
    return ""


def _step(facts: ChannelFacts | None) -> str:
    if facts is None or facts.resolution is None:
        return "unknown"
    share = facts.resolution_share
    return f"{facts.resolution:.4g} {facts.unit}" + (f", {100 * share:.3g} % of its spread" if share else "")


def _suspect_advice(suspect: str | None, channels: Mapping[str, ChannelFacts]) -> str:
    """Which input looks suspect and what to do about it."""
    inputs = [channels[c] for c in REQUIRED if c in channels]
    rates = [f.rate_hz for f in inputs if f.rate_hz]
    slow = f"the inputs come at {min(rates):.4g} Hz, a step the estimator may not cope with; " if rates and \
        min(rates) < SLOW_RATE else ""  # fmt: skip
    if suspect is None:
        shares = [(f.resolution_share, f) for f in inputs if f.resolution_share is not None]
        coarsest = max(shares, key=lambda x: x[0], default=None)
        which = f" (the coarsest: {coarsest[1].channel}, step {_step(coarsest[1])})" if coarsest else ""
        return f"{slow}no input's quantisation looks coarse{which}; try another --method, or its settings in --params"
    facts = channels.get(suspect)
    step = facts.resolution if facts is not None else None
    tell = f"[sensors.{suspect}] resolution = {step:.6g}" if step else f"[sensors.{suspect}]"
    return (f"{slow}{suspect} looks suspect (quantisation step {_step(facts)}): an estimator that takes its samples "
            f"as exact follows its steps; tell it the sensor's step ({tell} in --params) or try another --method")
