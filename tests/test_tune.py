"""`epslog tune`: bounds recovered on simulated logs, a search that never loses on its data."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EpslogError
from epslog.log import Log
from epslog.params import load_params
from epslog.references.bounds import BoundsSettings, estimate_bounds
from epslog.sim import simulate
from epslog.tune.files import tune_files
from epslog.tune.run import evaluate, prepare_cases, search
from epslog.tune.settings import SearchSettings


@pytest.fixture(scope="module")
def scenario_logs(params):
    return {name: simulate(name, params, rng=np.random.default_rng(21)) for name in ("paper", "parking", "lane_change")}


def true_bounds(log):
    t = log.time
    return (np.max(np.abs(np.gradient(log["driver_torque"], t))),
            np.max(np.abs(np.gradient(log["shaft_velocity"], t))))  # fmt: skip


@pytest.mark.parametrize("name", ["paper", "parking", "lane_change"])
def test_bounds_recovered_within_25_percent(scenario_logs, params, name):
    log = scenario_logs[name]
    L1, L2 = true_bounds(log)
    b = estimate_bounds([log], params)
    assert b.L1_measured == pytest.approx(L1, rel=0.25)
    assert b.L2_measured == pytest.approx(L2, rel=0.25)
    assert b.L1 == pytest.approx(1.5 * b.L1_measured) and b.params.observer.L1 == b.L1
    # the printed gains are (12) and (17) of the recommended bounds
    assert b.gains.k2 == pytest.approx(1.1 * b.L1 / params.plant.J_s)
    assert b.gains.k4 == pytest.approx(1.1 * params.plant.k_s * b.L2)


def test_L2_from_eq_13_without_motor_velocity(scenario_logs, params):
    log = scenario_logs["paper"]
    bare = Log(time=log.time, channels={k: v for k, v in log.channels.items() if k != "motor_velocity"})
    b = estimate_bounds([bare], params)
    assert b.L2_sources == ("eq. (13): y1 - (dy2/dt) / k_s",)
    assert b.L2_measured == pytest.approx(true_bounds(log)[1], rel=0.25)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_search_never_worse_than_start_and_holdout_is_honest(scenario_logs, params, seed):
    logs = [scenario_logs["lane_change"]]
    r = search(logs, params, settings=SearchSettings(budget=9, jobs=1, sigma=1.0), rng=np.random.default_rng(seed))
    assert r.evaluations == 9 and len(r.history) == 9
    assert r.objective_best <= r.objective_start
    assert r.objective_best == min(f for _, f in r.history)
    # the held-out figure is what the tuned parameters really give on data the search never scored
    cases = prepare_cases(logs, params, skip=1.0, holdout=0.3)
    assert not np.any(cases[0].tune & cases[0].holdout)
    f, h = evaluate(r.best, cases, [], params, "implicit")
    assert f == pytest.approx(r.objective_best) and h == pytest.approx(r.holdout_best)
    f0, h0 = evaluate(r.start, cases, [], params, "implicit")
    assert h0 == pytest.approx(r.holdout_start)


def test_parallel_search_scores_each_candidate_as_in_process(scenario_logs, params):
    # jobs=2: two candidates at a time, evaluated in worker processes; each score is the in-process one.
    logs = [scenario_logs["lane_change"]]
    r = search(logs, params, settings=SearchSettings(budget=5, population=2, jobs=2, sigma=1.0),
               rng=np.random.default_rng(4))  # fmt: skip
    assert r.evaluations == 5 and len(r.history) == 5
    cases = prepare_cases(logs, params, skip=1.0, holdout=0.3)
    for point, f in r.history:
        assert evaluate(point, cases, [], params, "implicit")[0] == pytest.approx(f, rel=1e-12)


def test_search_with_held_out_logs(scenario_logs, params):
    r = search([scenario_logs["paper"]], params, settings=SearchSettings(budget=3),
               holdout_logs=[scenario_logs["lane_change"]], rng=np.random.default_rng(0))  # fmt: skip
    assert r.holdout == "1 held-out log(s)" and r.holdout_best is not None


def test_search_errors(scenario_logs, params):
    logs = [scenario_logs["paper"]]
    with pytest.raises(EpslogError, match="cannot tune 'L3'; did you mean"):
        search(logs, params, settings=SearchSettings(vary=("L3",)), rng=np.random.default_rng(0))
    with pytest.raises(EpslogError, match="held-out share"):
        search(logs, params, settings=SearchSettings(holdout=0.8), rng=np.random.default_rng(0))


def test_tune_cli_writes_a_params_file(tmp_path):
    runner = CliRunner()
    log = tmp_path / "log.parquet"
    assert runner.invoke(cli, ["simulate", "--scenario", "lane_change", "--duration", "8", "-o", str(log)]).exit_code == 0
    out = tmp_path / "tuned.toml"
    res = runner.invoke(cli, ["tune", str(log), "--bounds", "--search", "--budget", "4", "-j", "1", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "L1  measured" in res.output and "held-out" in res.output and f"wrote {out}" in res.output
    assert "4 a round" in res.output and "floor: L1 >= " in res.output
    res = runner.invoke(cli, ["tune", str(log), "--bounds", "--search", "--budget", "3", "--population", "2",
                              "--below-bounds", "-j", "2"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "2 a round" in res.output and "no floor" in res.output
    tuned = load_params(out)
    assert runner.invoke(cli, ["estimate", str(log), "--params", str(out), "-o", str(tmp_path / "e.csv")]).exit_code == 0
    assert tuned.observer.L2 > 0
    res = runner.invoke(cli, ["tune", str(log)])
    assert res.exit_code == 2 and "say what to tune" in res.output
    res = runner.invoke(cli, ["tune", str(log), "--search", "--vary", "L1,gama", "-j", "1"])
    assert res.exit_code == 2 and "cannot tune 'gama'; did you mean 'gamma'" in res.output


@pytest.fixture(scope="module")
def short_log(params):
    return simulate("lane_change", params, rng=np.random.default_rng(5), duration=8.0)


def test_search_result_does_not_depend_on_the_number_of_jobs(short_log, params):
    # The same seed and population give the same search on any machine: 1, 2 or 3 processes (3 does not
    # divide the population of 4) evaluate the same candidates in the same order, to the last bit.
    def run(jobs):
        return search([short_log], params, settings=SearchSettings(budget=9, population=4, jobs=jobs, sigma=1.0),
                      rng=np.random.default_rng(7))  # fmt: skip

    first = run(1)
    assert first.evaluations == 9 and first.population == 4
    for jobs in (2, 3):
        r = run(jobs)
        assert r.history == first.history
        assert (r.best, r.objective_best, r.holdout_best, r.stopped_by) == (
            first.best, first.objective_best, first.holdout_best, first.stopped_by)  # fmt: skip
        assert r.params == first.params


def test_search_stays_at_or_above_the_measured_bounds(tmp_path, short_log):
    from epslog.outputs.tables import write_table

    path = write_table(tmp_path / "log.parquet", {"time": short_log.time, **short_log.channels})
    common = dict(bounds=BoundsSettings(), method="implicit")
    kept = tune_files([path], search_settings=SearchSettings(budget=17, jobs=1, sigma=1.0), **common)
    b, r = kept.bounds, kept.search
    assert r.start["L1"] == pytest.approx(1.5 * b.L1_measured) and r.lower == {"L1": b.L1_measured,
                                                                                "L2": b.L2_measured}
    assert all(p["L1"] >= b.L1_measured and p["L2"] >= b.L2_measured for p, _ in r.history)
    assert kept.params.observer.L1 >= b.L1_measured and kept.params.observer.L2 >= b.L2_measured
    assert "floor: L1 >= " in kept.format()
    # the same draws without the floor go below it: the option lifts it
    free = tune_files([path], search_settings=SearchSettings(budget=17, jobs=1, sigma=1.0, below_bounds=True),
                      **common)  # fmt: skip
    assert free.search.lower == {}
    assert any(p["L1"] < b.L1_measured or p["L2"] < b.L2_measured for p, _ in free.search.history)
    assert "no floor" in free.format()


def test_a_floor_above_the_start_is_refused(short_log, params):
    with pytest.raises(EpslogError, match="cannot tune 'L1': its starting value .* is below its floor"):
        search([short_log], params, settings=SearchSettings(budget=3), rng=np.random.default_rng(0),
               lower={"L1": 2 * params.observer.L1, "rack_force_q": 1.0})  # fmt: skip


def test_tuned_values_that_do_worse_on_held_out_data_are_not_written(tmp_path, monkeypatch):
    import dataclasses

    from epslog.tune import files

    runner = CliRunner()
    log = tmp_path / "log.parquet"
    assert runner.invoke(cli, ["simulate", "--scenario", "lane_change", "--duration", "8", "-o", str(log)]).exit_code == 0
    real = files.search

    def overfit(*args, **kwargs):  # the search as it is, its held-out score made worse than the start's
        r = real(*args, **kwargs)
        return dataclasses.replace(r, holdout_best=2.0 * r.holdout_start)

    monkeypatch.setattr(files, "search", overfit)
    out = tmp_path / "tuned.toml"
    res = runner.invoke(cli, ["tune", str(log), "--search", "--budget", "4", "-j", "1", "-o", str(out)])
    assert res.exit_code == 1, res.output
    assert "do worse on the held-out data" in res.output and f"{out} not written" in res.output
    assert not out.exists()
    res = runner.invoke(cli, ["tune", str(log), "--search", "--budget", "4", "-j", "1", "-o", str(out), "--force"])
    assert res.exit_code == 0, res.output  # asked for: written, and said so
    assert "written all the same: --force" in res.output and out.exists()
    import re

    tuned = load_params(out)
    shown = re.findall(r"^  (\w+) +\S+ -> (\S+)$", res.output, re.M)
    assert shown and all(float(getattr(tuned.observer, k)) == pytest.approx(float(v), rel=1e-4) for k, v in shown)
