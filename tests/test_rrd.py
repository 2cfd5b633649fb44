"""Rerun recordings: read back with RrdReader, verified by the bundled `rerun rrd verify`."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import read_log
from epslog.observers import estimate
from epslog.outputs.rrd import COLORS, read_rrd_series, recording_id_for


@pytest.fixture()
def sim_log(tmp_path):
    path = tmp_path / "sim.parquet"
    res = CliRunner().invoke(cli, ["simulate", "--scenario", "paper", "--duration", "2.5", "--seed", "2", "-o", str(path)])
    assert res.exit_code == 0, res.output
    return path


def static_chunks(path):
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static:
            rb = chunk.to_record_batch()
            out.setdefault(chunk.entity_path, {}).update({n: rb.column(n).to_pylist() for n in rb.schema.names})
    return out


def test_estimate_rrd_holds_every_series_exactly(tmp_path, sim_log, params):
    rrd = tmp_path / "run.rrd"
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    log = read_log(sim_log)
    est = estimate(log, params)
    series = read_rrd_series(rrd)
    assert set(series) == {"/driver_torque", "/rack_force", "/shaft_velocity", "/adaptive_gain", "/measured",
                           "/error/driver_torque", "/error/rack_force", "/error/shaft_velocity"}  # fmt: skip
    want_ns = np.round((log.time - log.time[0]) * 1e9).astype(np.int64)
    for entity, (t, _values) in series.items():
        assert len(t) == len(log), entity
        np.testing.assert_array_equal(t, want_ns)  # exact to the nanosecond
    # the testbed reference, the ground truth, then the estimate (drawn last: on top)
    np.testing.assert_array_equal(series["/driver_torque"][1][:, -1], est.driver_torque)
    np.testing.assert_array_equal(series["/rack_force"][1][:, 0], log["rack_force"])
    np.testing.assert_array_equal(series["/rack_force"][1][:, 1], log["rack_force_true"])
    np.testing.assert_array_equal(series["/rack_force"][1][:, 2], est.rack_force)
    # the error against the truth (the metrics' reference), in an entity of its own
    np.testing.assert_array_equal(series["/error/rack_force"][1][:, 0], est.rack_force - log["rack_force_true"])
    np.testing.assert_array_equal(series["/shaft_velocity"][1][:, -1], est.shaft_velocity)
    np.testing.assert_array_equal(series["/shaft_velocity"][1][:, 0], log["motor_velocity"] / params.plant.r_m)
    np.testing.assert_array_equal(series["/error/shaft_velocity"][1][:, 0], est.shaft_velocity - log["shaft_velocity"])
    np.testing.assert_array_equal(series["/adaptive_gain"][1][:, 0], est.kappa5)
    np.testing.assert_array_equal(series["/measured"][1][:, 1], log["torsion_bar_torque"])

    static = static_chunks(rrd)
    names = static["/rack_force"]["SeriesLines:names"][0]
    assert names == ["F sensor [N]", "F truth [N]", "F_hat [N]"]
    assert static["/error/rack_force"]["SeriesLines:names"][0] == ["F_hat - F truth [N]"]
    colors = static["/rack_force"]["SeriesLines:colors"][0]
    assert colors == [COLORS["reference"], COLORS["truth"], COLORS["estimate"]]
    assert static["/error/rack_force"]["SeriesLines:colors"][0] == [COLORS["error"]]
    widths = static["/rack_force"]["SeriesLines:widths"][0]
    assert widths[0] > widths[1] > widths[2]  # the estimate on top and thinnest: the others show beside it
    assert "k_s = 200.0" in static["/info/parameters"]["TextDocument:text"][0][0]
    assert "method: `implicit`" in static["/info/run"]["TextDocument:text"][0][0]


def test_recording_id_and_blueprint(tmp_path, sim_log):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "a.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)]).exit_code == 0
    reader = RrdReader(rrd)
    (entry,) = reader.recordings()
    assert entry.recording_id == recording_id_for(sim_log)
    (bp,) = reader.blueprints()
    views = {}
    for chunk in reader.stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in rb.schema.names:
            views[rb.column("ViewBlueprint:space_origin").to_pylist()[0][0]] = chunk.entity_path
    # a time-series panel per quantity and one per error (its own y axis), then the documents
    assert {"/driver_torque", "/rack_force", "/shaft_velocity", "/adaptive_gain", "/info/run", "/info/parameters",
            "/error/driver_torque", "/error/rack_force", "/error/shaft_velocity"} <= set(views)  # fmt: skip
    again = tmp_path / "b.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(again)]).exit_code == 0
    assert RrdReader(again).recordings()[0].recording_id == entry.recording_id


def test_rerun_rrd_verify(tmp_path, sim_log):
    rrd = tmp_path / "v.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)]).exit_code == 0
    env = dict(os.environ, HOME=str(tmp_path))  # the CLI's first-run banner and config stay in tmp
    res = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True,
                         env=env, check=False)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "verified without error" in (res.stdout + res.stderr)


def test_rrd_errors_leave_nothing(tmp_path, sim_log):
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "must end in .rrd" in res.output  # a bad option value
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(tmp_path / "nope" / "x.rrd")])
    assert res.exit_code == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim.parquet"]


def test_spawn_and_view_open_the_viewer(tmp_path, sim_log, monkeypatch):
    opened = []
    monkeypatch.setattr("epslog.outputs.viewer.open_viewer", lambda path, remove=None: opened.append((path, remove)))
    res = CliRunner().invoke(cli, ["view", str(sim_log)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--spawn", "--rrd", str(tmp_path / "s.rrd")])
    assert res.exit_code == 0, res.output
    assert len(opened) == 2 and opened[1] == (tmp_path / "s.rrd", None)  # the user's file: not to remove
    assert all(p.exists() and p.suffix == ".rrd" for p, _ in opened)
    assert len(read_rrd_series(opened[0][0])["/rack_force"][0]) == 2501
    assert opened[0][1] == opened[0][0].parent  # the temporary folder, for the viewer to remove once closed
    shutil.rmtree(opened[0][1])  # as the viewer would


def test_validate_rrd_has_references_errors_and_metrics(tmp_path, sim_log, params):
    from epslog.references import build_references

    rrd = tmp_path / "val.rrd"
    res = CliRunner().invoke(cli, ["validate", str(sim_log), "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    log = read_log(sim_log)
    est = estimate(log, params)
    refs = build_references(log, params)
    series = read_rrd_series(rrd)
    dt = series["/driver_torque"][1]
    np.testing.assert_array_equal(dt[:, 0], refs.reconstruction.values)  # T_d_ref of (1a)
    np.testing.assert_array_equal(dt[:, 1], log["driver_torque"])  # ground truth
    np.testing.assert_array_equal(dt[:, 2], est.driver_torque)
    np.testing.assert_array_equal(series["/error/driver_torque"][1][:, 0], est.driver_torque - log["driver_torque"])
    static = static_chunks(rrd)
    assert static["/driver_torque"]["SeriesLines:names"][0] == ["T_d_ref (1a) [Nm]", "T_d truth [Nm]",
                                                                 "T_d_hat [Nm]"]  # fmt: skip
    assert static["/driver_torque"]["SeriesLines:colors"][0] == [COLORS[r] for r in ("reference", "truth",
                                                                                     "estimate")]  # fmt: skip
    metrics = static["/info/metrics"]["TextDocument:text"][0][0]
    assert "```" not in metrics  # a Markdown table, not preformatted text that wraps
    rows = [line for line in metrics.splitlines() if line.startswith("| ")]
    assert rows[0] == "| metric | F [N] | T_d [Nm] | omega_t [rad/s] |"
    res_json = CliRunner().invoke(cli, ["validate", str(sim_log), "--json", "-"])
    import json

    rmse = json.loads(res_json.stdout)["quantities"]["rack_force"]["rmse"]
    assert f"| rmse | {rmse:.4g} |" in metrics
    assert "| metric | T_d vs (1a) [Nm] | F vs sensor [N] | omega_t vs motor [rad/s] |" in rows
    assert "- **F** (rack_force): rack_force_true channel (ground truth)" in metrics
    assert "against ground truth: rack_force, driver_torque, shaft_velocity" in metrics


def test_kalman_recording_has_no_adaptive_gain(tmp_path, sim_log):
    rrd = tmp_path / "k.rrd"
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--method", "kalman", "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    assert set(read_rrd_series(rrd)) == {"/driver_torque", "/rack_force", "/shaft_velocity", "/measured",
                                         "/error/driver_torque", "/error/rack_force", "/error/shaft_velocity"}


def test_a_long_log_is_recorded_as_an_overview_that_keeps_every_peak(tmp_path, params):
    """Past --rrd-max-samples each entity holds min/max per bucket; the recording and stderr say so."""
    from epslog.errors import EpslogWarning
    from epslog.outputs.rrd import Group, RrdWriter, Series

    n = 200_003
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(8)
    values = np.cumsum(rng.standard_normal((n, 3)), axis=0)
    values[123_456, 1] = 1e6  # one spike must survive
    group = Group(path="/measured", title="m", series=tuple(Series(name=f"s{j}", role="measured",
                                                                   values=values[:, j]) for j in range(3)))  # fmt: skip
    rrd = tmp_path / "long.rrd"
    with pytest.warns(EpslogWarning, match=r"200003 samples, more than --rrd-max-samples 6000: the recording holds "
                                           r"an overview.* bucket of 201 samples \(0\.201 s\)"):  # fmt: skip
        with RrdWriter(rrd, time=t, recording_id="x", panels=(), documents=("/info/run",),
                       max_samples=6000) as writer:  # fmt: skip
            writer.send(group)
            writer.document("/info/run", "# run\n")
    ns, kept = read_rrd_series(rrd)["/measured"]
    assert len(ns) <= 6000
    np.testing.assert_array_equal(kept.max(axis=0), values.max(axis=0))
    np.testing.assert_array_equal(kept.min(axis=0), values.min(axis=0))
    index = np.round(ns / 1e6).astype(int)  # the kept samples, at their own times
    np.testing.assert_array_equal(kept, values[index])
    assert ns[0] == 0 and index[-1] == n - 1
    doc = static_chunks(rrd)["/info/run"]["TextDocument:text"][0][0]
    assert "## Resolution" in doc and "bucket of 201 samples" in doc


def test_rrd_max_samples_on_the_command_line(tmp_path, sim_log):
    from epslog.cli import RRD_MAX_SAMPLES
    from epslog.outputs.rrd import DEFAULT_MAX_SAMPLES

    assert RRD_MAX_SAMPLES == DEFAULT_MAX_SAMPLES
    for command in ("estimate", "validate"):
        rrd = tmp_path / f"{command}.rrd"
        res = CliRunner().invoke(cli, [command, str(sim_log), "--rrd", str(rrd), "--rrd-max-samples", "600"])
        assert res.exit_code == 0, res.output
        lines = [line for line in res.stderr.splitlines() if "--rrd-max-samples" in line]
        assert len(lines) == 1 and lines[0].startswith(f"Warning: {rrd}: 2501 samples, more than --rrd-max-samples 600")
        assert all(len(t) <= 600 for t, _ in read_rrd_series(rrd).values())
        full = tmp_path / f"{command}_full.rrd"
        res = CliRunner().invoke(cli, [command, str(sim_log), "--rrd", str(full)])
        assert "--rrd-max-samples" not in res.stderr and len(read_rrd_series(full)["/rack_force"][0]) == 2501
    res = CliRunner().invoke(cli, ["validate", str(sim_log), "--rrd", str(tmp_path / "x.rrd"), "--rrd-max-samples", "5"])
    assert res.exit_code == 2 and "--rrd-max-samples" in res.output


def test_screenshot_shows_estimate_reference_truth_and_error(tmp_path, sim_log):
    """The recording as a user sees it: the Rerun viewer under Xvfb, every trace's colour on screen (none
    hidden under another, no panel left empty).  Skipped where Xvfb, Pillow or a Vulkan driver is missing
    (Debian's xvfb and mesa-vulkan-drivers; the software renderer takes 5 to 20 s)."""
    import shutil

    image = pytest.importorskip("PIL.Image")
    if shutil.which("xvfb-run") is None:
        pytest.skip("no xvfb-run (Debian's xvfb)")
    rrd = tmp_path / "shot.rrd"
    assert CliRunner().invoke(cli, ["validate", str(sim_log), "--rrd", str(rrd)]).exit_code == 0
    png = tmp_path / "shot.png"
    env = {**os.environ, "HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "data"),
           "XDG_CONFIG_HOME": str(tmp_path / "config"), "XDG_CACHE_HOME": str(tmp_path / "cache")}  # fmt: skip
    res = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1400x900x24", sys.executable, "-m", "rerun",
                          "--renderer", "vulkan", "--window-size", "1200x800", "--screenshot-to", str(png), str(rrd)],
                         env=env, capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    if res.returncode != 0 or not png.exists():
        pytest.skip(f"the viewer could not render here (vulkan?): {res.stderr.strip().splitlines()[-1:]}")
    pixels = np.asarray(image.open(png).convert("RGB")).reshape(-1, 3).astype(int)

    def share(rgba):
        rgb = np.array([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255])
        return np.mean(np.abs(pixels - rgb).sum(axis=1) < 40)

    for role in ("estimate", "reference", "truth", "error"):
        assert share(COLORS[role]) > 1e-4, role  # each colour is on screen, none hidden under another


def _small_files():  # each file the child writes ends at 3 MB: a disk that fills while the recording is written
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (3 << 20, 3 << 20))


@pytest.mark.parametrize("command", [["estimate", "-o", "e.parquet", "--rrd", "e.rrd"],
                                     ["validate", "--json", "v.json", "--rrd", "v.rrd"]])  # fmt: skip
def test_a_recording_that_cannot_be_written_leaves_no_output_at_all(tmp_path, command):
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "paper.parquet"
    proc = subprocess.run([sys.executable, "-m", "epslog", command[0], str(log), *command[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, preexec_fn=_small_files)  # fmt: skip
    assert proc.returncode == 4, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]  # one line
    assert proc.stderr.startswith(f"Error: {command[-1]}: cannot write the recording")
    assert list(tmp_path.iterdir()) == []  # neither the recording nor the table or JSON beside it


def test_the_layout_has_no_empty_panel_no_legend_on_the_traces_and_k5_from_zero(tmp_path):
    """A log without a rack force sensor gets no F error panel; legends are off (the colours are in the titles);
    the adaptive gain's panel opens on 0 to a tenth above its largest value."""
    import pandas as pd
    import rerun.blueprint as rrb

    from epslog.observers.run import estimate
    from epslog.outputs.rrd import axis_ranges, blueprint, panels_for

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "lane_change.parquet"
    frame = pd.read_parquet(log).drop(columns=["rack_force", "rack_force_true"])
    assert "/error/rack_force" not in panels_for("implicit", frame.columns)
    assert "/error/rack_force" in panels_for("implicit", pd.read_parquet(log).columns)
    assert "/error/shaft_velocity" not in panels_for("implicit", ["wheel_velocity"])
    from epslog.io import read_log
    from epslog.outputs.rrd import quantity_groups
    from epslog.params import default_params
    from epslog.references import build_references

    whole = read_log(log)
    est = estimate(whole, default_params(), method="implicit")
    groups = quantity_groups(whole, est, build_references(whole, default_params()))
    ranges = axis_ranges(est, groups, whole.time)
    lo, hi = ranges["/adaptive_gain"]
    assert lo == 0.0 and hi == pytest.approx(1.1 * np.nanmax(est.kappa5))
    error = next(g for g in groups if g.path == "/error/driver_torque").series[0].values
    after = np.abs(error[whole.time >= whole.time[0] + 1.0])
    lo, hi = ranges["/error/driver_torque"]
    assert lo == -hi and 1.1 * after.max() <= hi <= 5.5 * after.max()  # symmetric, the data a fifth of it or more
    mantissa = hi / 10 ** np.floor(np.log10(hi))
    assert mantissa == pytest.approx(1) or mantissa == pytest.approx(2)  # labelled at powers of ten
    bp = blueprint(panels_for("implicit", frame.columns), ["/info/run"], axis_ranges(est))
    assert isinstance(bp, rrb.Blueprint)
    rrd = tmp_path / "noforce.rrd"
    frame.to_parquet(tmp_path / "noforce.parquet")
    assert CliRunner().invoke(cli, ["estimate", str(tmp_path / "noforce.parquet"), "--rrd", str(rrd)]).exit_code == 0
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    (store,) = reader.blueprints()
    origins, legends = set(), []
    for chunk in reader.stream(store=store).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in rb.schema.names:
            origins.add(rb.column("ViewBlueprint:space_origin").to_pylist()[0][0])
        legends += [rb.column(n).to_pylist() for n in rb.schema.names if n.startswith("PlotLegend:visible")]
    assert "/error/rack_force" not in origins and "/error/driver_torque" in origins
    assert legends and all(v == [[False]] for v in legends)


@pytest.mark.parametrize(("largest", "bound"), [(45.0, 100.0), (0.1667, 0.2), (0.09, 0.1), (0.0910, 0.2),
                                                (1.5, 2.0), (18.0, 20.0), (19.0, 100.0), (1e-7, 2e-7)])  # fmt: skip
def test_an_error_panel_opens_on_a_range_the_viewer_labels(largest, bound):
    from epslog.outputs.rrd import tick_bound

    assert tick_bound(largest) == pytest.approx(bound)
