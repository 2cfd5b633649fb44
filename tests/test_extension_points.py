"""A new method and a new block reader are one registry entry each: validation runs them untouched.

The method below is declared here, outside the package, and registered for
the test only: ``validate`` runs it over a log in memory, block by block and
over a Parquet file read in row groups, with the same metrics.  The CSV
format is given a block reader (declared here too) and a CSV log is then
validated block by block with the metrics of the whole-file read.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_streaming import _assert_same

import epslog
from epslog.io import registry
from epslog.io.blocks import TableBlocks
from epslog.io.csv import read_csv
from epslog.io.source import TableSource
from epslog.io.table import Table
from epslog.observers import methods
from epslog.observers.estimates import Estimates
from epslog.observers.streams import EstimatorStream
from epslog.outputs.tables import write_table
from epslog.validation import validate as validation
from epslog.validation.validate import validate_file, validate_log

SETTINGS = epslog.ValidationSettings(skip=1.0, segments=["a=3:9"])


def _toy(time, wheel_velocity, torsion_bar_torque, motor_torque, params):
    """A memoryless estimator: the torsion bar torque as the driver's, the wheel velocity as the shaft's, and
    the rack force of the torques through the gear ratios."""
    p = params.plant
    nan = np.full(time.shape, np.nan)
    rack = (np.asarray(torsion_bar_torque) + p.r_m * np.asarray(motor_torque)) / p.r_t
    return Estimates(time=np.asarray(time), driver_torque=np.asarray(torsion_bar_torque, dtype=float),
                     shaft_velocity=np.asarray(wheel_velocity, dtype=float), rack_force=rack, kappa5=nan,
                     method="toy", diagnostics={"toy": True})  # fmt: skip


def run_toy(time, y1, y2, tm, params, *, method, restarts, source):
    return _toy(time, y1, y2, tm, params)


class ToyStream(EstimatorStream):
    method = "toy"

    def __init__(self, params):
        self.params = params

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts=()):
        return _toy(time, wheel_velocity, torsion_bar_torque, motor_torque, self.params)


def open_toy(params, access, *, method):
    return ToyStream(params)


def load_toy():
    """Nothing compiled to load."""


def toy_start(logs, params, keys):
    return {}


TOY = methods.Method(name="toy", summary="memoryless: for the test of the registry", causal=True,
                     outputs=("driver_torque", "shaft_velocity", "rack_force"), reads=("plant",), tune_table="plant",
                     tunable=(), default_vary=(), runner=f"{__name__}:run_toy", stream=f"{__name__}:open_toy",
                     loader=f"{__name__}:load_toy", tune_start=f"{__name__}:toy_start")  # fmt: skip


@pytest.fixture()
def toy(monkeypatch):
    monkeypatch.setitem(methods.METHODS, "toy", TOY)
    return "toy"


def test_a_registered_method_is_validated_whole_and_in_blocks(toy, paper_log, tmp_path, monkeypatch):
    params = epslog.load_params()
    whole = validate_log(paper_log, params, method=toy, settings=SETTINGS)
    assert whole.method == "toy" and whole.estimates.diagnostics == {"toy": True}
    np.testing.assert_array_equal(whole.estimates.driver_torque, paper_log["torsion_bar_torque"])
    blocks = validate_log(paper_log, params, method=toy, settings=SETTINGS, block=1500)
    _assert_same(whole, blocks)

    path = write_table(tmp_path / "log.parquet", {"time": paper_log.time, **paper_log.channels})
    monkeypatch.setattr(validation, "STREAM_ROWS", 0)
    monkeypatch.setattr(validation, "BLOCK", 2500)
    from_file = validate_file(path, params=params, method=toy, settings=SETTINGS)
    assert from_file.estimates is None  # read in row groups
    _assert_same(whole, from_file)


def open_csv_blocks(path, options, *, min_rows, block, channels):
    """A block reader for CSV files: the file's table cut into blocks of ``block`` rows (a reader a format would
    declare where its file can be read in pieces)."""
    table = read_csv(path, comment=options.comment)
    n = table.rows if table.rows is not None else len(next(iter(table.columns.values())))
    if n < min_rows:
        return None
    probe = dataclasses.replace(table, columns={k: v[:2] for k, v in table.columns.items()}, rows=2)
    src = TableSource.of(probe, options, fmt="csv", notes=[])

    def batches(only=None, groups=None):
        for a in range(0, n, block):
            cols = {k: v[a : a + block] for k, v in table.columns.items() if only is None or k in only}
            yield Table(columns=cols, source=str(path), units=table.units, rows=min(block, n - a),
                        row_offset=table.row_offset + a)  # fmt: skip

    return TableBlocks(path=path, n=n, pieces=[n], batches=batches, fmt="csv", time_column=src.time_column,
                       options=options, channels=channels)  # fmt: skip


def test_a_format_that_declares_a_block_reader_is_validated_in_blocks(paper_log, tmp_path, monkeypatch):
    path = write_table(tmp_path / "log.csv", {"time": paper_log.time, **paper_log.channels})
    params = epslog.load_params()
    whole = validate_file(path, params=params, settings=SETTINGS)
    assert whole.estimates is not None  # CSV has no block reader: read whole

    csv = dataclasses.replace(registry.format_named("csv"), block_reader=f"{__name__}:open_csv_blocks")
    monkeypatch.setitem(registry._BY_NAME, "csv", csv)
    for suffix in csv.suffixes:
        monkeypatch.setitem(registry._BY_SUFFIX, suffix, csv)
    monkeypatch.setattr(validation, "STREAM_ROWS", 0)
    monkeypatch.setattr(validation, "BLOCK", 3000)
    blocks = validate_file(path, params=params, settings=SETTINGS)
    assert blocks.estimates is None  # read by the declared block reader
    _assert_same(whole, blocks)
    assert blocks.residuals.keys() == whole.residuals.keys() and whole.residuals
