"""Accuracy of every method on the shipped simulated sample logs, against their ground truth.

RMSE after the first second: driver torque and rack force relative to the
peak of the truth, shaft velocity in rad/s.  Then the same runs (scenario,
seed 1, the sample logs' parameters, which the methods are given) recorded
through each sensor profile of :data:`epslog.sim.SENSOR_PROFILES`, as
``epslog simulate --sensors NAME`` writes them and a reader reads them back
(channels on clocks of their own aligned onto the truth's 1 kHz, as ``epslog estimate --rate
1000`` reads them, so that every profile is scored at the same instants).  Then the
calibration of the second vehicle (``sample_logs/vehicle_b``): the plant identified from its
robot and release logs, and every method on two other logs of the vehicle
with the true plant, the identified one and the preset's, side by side.
Run from the repository root::

    python -m benchmarks.accuracy
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epslog.io import read_log
from epslog.observers import estimate
from epslog.params import load_params

ROOT = Path(__file__).resolve().parent.parent


def main() -> list[dict]:
    rows = []
    for name in ("paper", "parking", "lane_change"):
        log = read_log(ROOT / "sample_logs" / f"{name}.parquet")
        params = load_params(ROOT / "sample_logs" / "params.toml")
        sel = log.time >= log.time[0] + 1.0
        T_d, om, F = log["driver_torque"][sel], log["shaft_velocity"][sel], log["rack_force_true"][sel]
        for method in ("implicit", "euler", "kalman", "smoother"):
            est = estimate(log, params, method=method)
            rmse = lambda a, b: float(np.sqrt(np.mean((a[sel] - b) ** 2)))  # noqa: E731
            rows.append({
                "log": f"{name}.parquet", "method": method,
                "driver_torque_pct": 100 * rmse(est.driver_torque, T_d) / np.max(np.abs(T_d)),
                "rack_force_pct": 100 * rmse(est.rack_force, F) / np.max(np.abs(F)),
                "shaft_velocity": rmse(est.shaft_velocity, om),
                "max_T_d": float(np.max(np.abs(T_d))), "max_F": float(np.max(np.abs(F))),
            })  # fmt: skip
    print("| log | method | RMSE T_d / max abs T_d | RMSE F / max abs F | RMSE omega_t [rad/s] |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['log']} | {r['method']} | {r['driver_torque_pct']:.2f} % of {r['max_T_d']:.2f} Nm "
              f"| {r['rack_force_pct']:.2f} % of {r['max_F']:.0f} N | {r['shaft_velocity']:.4f} |")  # fmt: skip
    return rows


SCENARIOS = ("paper", "parking", "lane_change")
#: The rate the declared profiles are scored at [Hz]: the simulated truth's.
EVALUATION_RATE = 1000.0
METHODS = ("implicit", "euler", "kalman", "smoother")


def sensor_profiles(seed: int = 1, profiles: tuple[str, ...] | None = None) -> list[dict]:
    """Every method on the sample logs' runs recorded through each sensor profile: T_d and F RMSE, % of the peak,
    scored at :data:`EVALUATION_RATE` (a recording of clocks of its own aligned onto it, :func:`on_rate`)."""
    import warnings

    from epslog.sim import SENSOR_PROFILES, SimulationSettings, export_raster, simulate

    params = load_params(ROOT / "sample_logs" / "params.toml")
    rows, notes = [], {}
    for profile in SENSOR_PROFILES.values():
        if profiles is not None and profile.name not in profiles:
            continue
        logs = {}
        for scenario in SCENARIOS:
            log = simulate(scenario, params, rng=np.random.default_rng(seed),
                           settings=SimulationSettings(sensors=profile.sensors()))  # fmt: skip
            logs[scenario] = export_raster(log, profile.resample) if profile.resample else on_rate(log)
        for method in METHODS:
            row = {"profile": profile.name, "method": method}
            for scenario, log in logs.items():
                sel = log.time >= 1.0
                T_d, F = log["driver_torque"][sel], log["rack_force_true"][sel]
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    est = estimate(log, params, method=method)
                for w in caught:
                    notes.setdefault(str(w.message).split(":")[-1].strip()[:160], set()).add(
                        f"{profile.name}/{scenario}/{method}"
                    )
                row[scenario] = (100 * _rmse(est.driver_torque[sel], T_d) / np.max(np.abs(T_d)),
                                 100 * _rmse(est.rack_force[sel], F) / np.max(np.abs(F)))  # fmt: skip
            rows.append(row)
    _print_profiles(rows, "sensors")
    for message, where in notes.items():
        print(f"warning in {len(where)} runs ({', '.join(sorted(where)[:3])}{', ...' if len(where) > 3 else ''}): "
              f"{message}")  # fmt: skip
    return rows


def on_rate(log, rate: float = EVALUATION_RATE):
    """A log whose channels came on clocks of their own (``log.recorded``) aligned onto ``rate`` Hz, as a reader
    aligns a file with ``rate`` (``epslog estimate --rate``), so that it is scored at the truth's instants; a log
    on one clock as it is."""
    if not log.recorded:
        return log
    from epslog.align.series import Clock, Series, align

    own = {name: log.recorded.get(name, (log.time, values)) for name, values in log.channels.items()}
    clocks = {}
    series = [Series(name, v, clocks.setdefault(id(t), Clock(time=t, label=f"the clock of '{name}'")))
              for name, (t, v) in own.items()]  # fmt: skip
    return align(series, source=log.source, rate=rate)


def _print_profiles(rows: list[dict], title: str) -> None:
    """One Markdown row per profile and method: T_d / F of each scenario."""
    print(f"\n| {title} | method | " + " | ".join(f"{s}: T_d / F [%]" for s in SCENARIOS) + " |")
    print("|---|---|" + "---|" * len(SCENARIOS))
    for r in rows:
        cells = " | ".join(f"{r[s][0]:.3g} / {r[s][1]:.3g}" for s in SCENARIOS)
        print(f"| {r['profile']} | {r['method']} | {cells} |")


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def calibration() -> list[dict]:
    """Identify vehicle B, then compare the methods with its true, identified and preset plants."""
    from dataclasses import replace

    from epslog.identify.plant import identify
    from epslog.identify.settings import HandsOff, IdentifySettings
    from epslog.params import default_params
    from epslog.sim import simulate

    folder = ROOT / "sample_logs" / "vehicle_b"
    truth = load_params(folder / "truth.toml")
    windows = tuple(HandsOff(start=a, end=b, log="release") for a, b in ((3.1, 5.0), (7.6, 9.5), (13.1, 15.0)))
    found = identify([read_log(folder / "robot.parquet"), read_log(folder / "release.parquet")], default_params(),
                     names=["robot", "release"], settings=IdentifySettings(hands_off=windows))  # fmt: skip
    sets = {"true": replace(found.params, plant=truth.plant), "identified": found.params,
            "preset": replace(found.params, plant=default_params().plant)}  # fmt: skip
    rows = []
    for scenario, seed in (("lane_change", 21), ("paper", 22)):
        log = simulate(scenario, truth, rng=np.random.default_rng(seed))
        sel = log.time >= 1.0
        T_d, om, F = log["driver_torque"][sel], log["shaft_velocity"][sel], log["rack_force_true"][sel]
        for method in ("implicit", "euler", "kalman", "smoother"):
            row = {"log": scenario, "method": method}
            for name, params in sets.items():
                est = estimate(log, params, method=method)
                row[name] = (100 * _rmse(est.driver_torque[sel], T_d) / np.max(np.abs(T_d)),
                             100 * _rmse(est.rack_force[sel], F) / np.max(np.abs(F)),
                             _rmse(est.shaft_velocity[sel], om))  # fmt: skip
            rows.append(row)
    print("\n| log | method | true plant: T_d, F, omega_t | identified | ratio identified/true | preset |")
    print("|---|---|---|---|---|---|")
    cell = lambda v: f"{v[0]:.3f} %, {v[1]:.2f} %, {v[2]:.4f}"  # noqa: E731
    for r in rows:
        ratio = ", ".join(f"{i / t:.3f}" for i, t in zip(r["identified"], r["true"]))
        print(f"| {r['log']} | {r['method']} | {cell(r['true'])} | {cell(r['identified'])} | {ratio} "
              f"| {cell(r['preset'])} |")  # fmt: skip
    return rows


def stiffness_sensitivity(steps: int = 13, span: float = 0.003) -> list[dict]:
    """How each method's errors on vehicle B's paper log (the calibration's) move with ``k_s`` alone off the truth
    by up to ``span`` (relative): the RMSE of T_d and F relative to that with the true ``k_s``, per offset."""
    from dataclasses import replace

    from epslog.sim import simulate

    truth = load_params(ROOT / "sample_logs" / "vehicle_b" / "truth.toml")
    log = simulate("paper", truth, rng=np.random.default_rng(22))
    sel = log.time >= 1.0
    T_d, F = log["driver_torque"][sel], log["rack_force_true"][sel]
    offsets = np.linspace(-span, span, steps)
    rows = []
    for method in ("implicit", "euler", "kalman"):
        errors = []
        for d in offsets:
            p = replace(truth, plant=replace(truth.plant, k_s=truth.plant.k_s * (1.0 + d)))
            est = estimate(log, p, method=method)
            errors.append((_rmse(est.driver_torque[sel], T_d), _rmse(est.rack_force[sel], F)))
        base = errors[steps // 2]
        rows.append({"method": method, "offsets": offsets, "ratios": [(a / base[0], b / base[1]) for a, b in errors]})
    print("\n| method | " + " | ".join(f"k_s {100 * d:+.2f} %: T_d, F" for d in offsets) + " |")
    print("|---|" + "---|" * steps)
    for r in rows:
        print(f"| {r['method']} | " + " | ".join(f"{a:.3f}, {b:.3f}" for a, b in r["ratios"]) + " |")
    return rows


def declared_profiles(seed: int = 1, profiles: tuple[str, ...] | None = None) -> list[dict]:
    """The Kalman methods on each profile's recording as a file, told of its sensors: the profile's tables of
    the three inputs (offset, delay, resolution, angle) in the parameter file, as ``identify`` and ``validate``
    report them, applied as ``epslog estimate`` applies them (the delays when the file is read).  Scored at
    :data:`EVALUATION_RATE`, a file of clocks of its own read onto it (``epslog estimate --rate 1000``)."""
    import tempfile
    from dataclasses import replace

    from epslog.sim import SENSOR_PROFILES

    params = load_params(ROOT / "sample_logs" / "params.toml")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for profile in SENSOR_PROFILES.values():
            if profiles is not None and profile.name not in profiles:
                continue
            inputs = {c: s for c, s in profile.sensors().items() if c in ("wheel_velocity", "torsion_bar_torque",
                                                                         "motor_torque")}  # fmt: skip
            told = replace(params, sensors=inputs)
            for method in ("kalman", "smoother"):
                row = {"profile": profile.name, "method": method}
                for scenario in SCENARIOS:
                    row[scenario] = _file_errors(Path(tmp) / f"{profile.name}-{scenario}.mcap", scenario, seed,
                                                 profile.name, method, params=params, told=told)  # fmt: skip
                rows.append(row)
    _print_profiles(rows, "sensors (declared)")
    return rows


#: What the done-when configuration of the ``ecu-1ms`` profile tells the estimators: the torque sensor's offset
#: and the motor torque's delay, nothing of the wheel velocity's encoder.  The release scenario's ``--hands-off``
#: windows give the offset there; the other scenarios have none, so the profile's value stands in for them.
GIVEN = {"torsion_bar_torque": {"offset"}, "motor_torque": {"delay"}}
#: The scenarios of :func:`given_profiles`: those above and the release tests, whose windows measure the offset.
GIVEN_SCENARIOS = (*SCENARIOS, "release")


def given_profiles(seeds: tuple[int, ...] = (1, 2), profile: str = "ecu-1ms") -> list[dict]:
    """The Kalman methods on a profile's recordings told only what a user gives (:data:`GIVEN`; on the release
    scenario its hands-off windows in place of the offset): T_d and F RMSE, % of the peak, per seed."""
    import tempfile
    from dataclasses import fields, replace

    from epslog.params import SensorParams
    from epslog.references.settings import HandsOff, SensorSettings
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.scenarios import RELEASES

    params = load_params(ROOT / "sample_logs" / "params.toml")
    tables = SENSOR_PROFILES[profile].sensors()
    plain = SensorParams()
    told = replace(params, sensors={c: replace(plain, **{f.name: getattr(tables[c], f.name) for f in fields(plain)
                                                          if f.name in keys})
                                    for c, keys in GIVEN.items()})  # fmt: skip
    # the driver lets go at each window's start: the first 0.1 s is the torque falling to zero
    windows = SensorSettings(hands_off=tuple(HandsOff(start=a + 0.1, end=b) for a, b in RELEASES))
    delay_only = replace(told, sensors={c: v for c, v in told.sensors.items() if c != "torsion_bar_torque"})
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for method in ("kalman", "smoother"):
                row = {"profile": f"{profile}, seed {seed}", "method": method}
                for scenario in GIVEN_SCENARIOS:
                    path = Path(tmp) / f"{profile}-{scenario}-{seed}.mcap"
                    hands = scenario == "release"
                    row[scenario] = _file_errors(path, scenario, seed, profile, method, params=params,
                                                 told=delay_only if hands else told,
                                                 sensors=windows if hands else None)  # fmt: skip
                rows.append(row)
    print("\n| sensors (offset and delay given) | method | " + " | ".join(f"{s}: T_d / F [%]" for s in GIVEN_SCENARIOS)
          + " |")  # fmt: skip
    print("|---|---|" + "---|" * len(GIVEN_SCENARIOS))
    for r in rows:
        cells = " | ".join(f"{r[s][0]:.3g} / {r[s][1]:.3g}" for s in GIVEN_SCENARIOS)
        print(f"| {r['profile']} | {r['method']} | {cells} |")
    return rows


def _file_errors(path: Path, scenario: str, seed: int, profile: str, method: str, *, params, told,
                 sensors=None) -> tuple[float, float]:  # fmt: skip
    """T_d and F RMSE after the first second [% of the peak] of ``method`` on the scenario's recording through
    ``profile`` as a file (written to ``path`` if absent), as ``epslog estimate`` runs it.

    A file of clocks of its own is read onto the truth's 1 kHz, so that every profile's estimates are scored
    at the same instants (between two messages: the filter's prediction).
    """
    import warnings

    from epslog.estimation.estimate import estimate_file
    from epslog.io.options import ReadOptions
    from epslog.observers.clocks import recorded_inputs
    from epslog.sim.files import simulate_file

    if not path.exists():
        simulate_file(path, scenario=scenario, seed=seed, params=params, sensors=profile)
    truth = read_log(path)
    read = ReadOptions(rate=EVALUATION_RATE) if recorded_inputs(truth.recorded) else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = estimate_file(path, params=told, method=method, read=read, sensors=sensors).estimates
    sel = est.time >= 1.0
    cells = []
    for e, name in ((est.driver_torque, "driver_torque"), (est.rack_force, "rack_force_true")):
        t, v = truth.recorded.get(name, (truth.time, truth[name]))
        ref = np.interp(est.time, t, v)[sel]
        cells.append(100 * _rmse(e[sel], ref) / np.max(np.abs(ref)))
    return cells[0], cells[1]


if __name__ == "__main__":
    main()
    sensor_profiles()
    declared_profiles()
    given_profiles()
    calibration()
    stiffness_sensitivity()
