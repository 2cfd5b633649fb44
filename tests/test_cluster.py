"""`epslog batch --cluster` on a Dask LocalCluster started by the test: the same report as a local run."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from epslog.cli import cli

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    runner = CliRunner()
    for i, scenario in enumerate(("paper", "lane_change", "parking")):
        res = runner.invoke(cli, ["simulate", "--scenario", scenario, "--duration", "3", "--seed", str(i),
                                  "-o", str(folder / f"{i}_{scenario}.parquet")])  # fmt: skip
        assert res.exit_code == 0, res.output
    (folder / "9_broken.parquet").write_bytes(b"PAR1 not really")
    return folder


def _quantities(report):
    return {o["log"]: (o["status"], o["result"] and o["result"]["quantities"]) for o in report["logs"]}


def test_cluster_report_equals_local_report(tmp_path, logs):
    local = tmp_path / "local.json"
    res = CliRunner().invoke(cli, ["batch", str(logs), "--report", str(local), "-j", "1",
                                   "--fail-if", "rack_force.nrmse > 0.05"])  # fmt: skip
    assert res.exit_code == 3, res.output  # the broken log is the worst
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        remote = tmp_path / "cluster.json"
        res = CliRunner().invoke(cli, ["batch", str(logs), "--report", str(remote), "--cluster", lc.scheduler_address,
                                       "--fail-if", "rack_force.nrmse > 0.05"])  # fmt: skip
    assert res.exit_code == 3, res.output
    a, b = json.loads(local.read_text()), json.loads(remote.read_text())
    assert len(b["logs"]) == 4
    qa, qb = _quantities(a), _quantities(b)
    assert set(qa) == set(qb)
    for path in qa:
        assert qa[path][0] == qb[path][0]
        if qa[path][1]:
            assert qa[path][1] == qb[path][1]  # bit-identical metrics


def test_unreachable_scheduler_is_one_error(logs):
    from epslog.batch.run import run_batch
    from epslog.errors import EpslogError

    with pytest.raises(EpslogError, match="^cannot connect to the Dask scheduler at tcp://127.0.0.1:9"):
        from epslog.batch.settings import BatchSettings

        run_batch([str(logs)], settings=BatchSettings(cluster="tcp://127.0.0.1:9", cluster_timeout=0.5))
