"""``--fail-if`` gates: parsing, clear errors, evaluation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.errors import EXIT_USAGE
from epslog.metrics import QuantityMetrics
from epslog.validation.gates import GateError, evaluate_gate, evaluate_gates, parse_gate
from epslog.validation.result import SegmentResult, ValidationResult
from epslog.validation.settings import Segment, ValidationSettings


def _metrics(**changes):
    base = dict(rmse=10.0, mae=8.0, max_abs=40.0, bias=1.0, nrmse=0.04, nrmse_peak=0.02, r2=0.99, pearson=0.995,
                lag_s=0.003, convergence_s=0.2, in_band=0.97, band=50.0, n=1000, peak=500.0, range=250.0)
    base.update(changes)
    return QuantityMetrics(**base)


def _result():
    hold = SegmentResult(segment=Segment(name="hold", start=11.0, end=14.0), window=(11.0, 14.0),
                         quantities={"rack_force": _metrics(nrmse=0.08)})
    return ValidationResult(
        log="x.parquet", method="implicit", params_source="preset", settings=ValidationSettings(), window=(1.0, 22.0),
        quantities={"rack_force": _metrics(), "driver_torque": _metrics(rmse=0.05, convergence_s=math.nan)},
        references={"rack_force": "rack_force sensor", "driver_torque": "eq. (1a)"},
        missing={"shaft_velocity": "no motor_velocity channel"},
        segments={"hold": hold},
    )


def test_parse_a_gate():
    g = parse_gate("  rack_force.nrmse > 0.05 ")
    assert (g.quantity, g.metric, g.op, g.threshold, g.segment) == ("rack_force", "nrmse", ">", 0.05, None)
    assert g.text == "rack_force.nrmse > 0.05"
    g = parse_gate("driver_torque.rmse@hold<=1e-2")
    assert (g.op, g.threshold, g.segment, g.key) == ("<=", 0.01, "hold", "driver_torque.rmse@hold")


@pytest.mark.parametrize("op", ["<", "<=", ">", ">=", "==", "!="])
def test_every_operator(op):
    value = 0.04
    import operator

    fn = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq,
          "!=": operator.ne}[op]
    for threshold in (0.03, 0.04, 0.05):
        res = evaluate_gate(parse_gate(f"rack_force.nrmse {op} {threshold}"), _result())
        assert res.failed is fn(value, threshold)
        assert res.value == value


@pytest.mark.parametrize(
    "text, message",
    [
        ("rack_force.nrmse", "expected QUANTITY.METRIC OP NUMBER"),
        ("rack_force nrmse > 1", "expected QUANTITY.METRIC OP NUMBER"),
        ("rack_force.nrmse => 1", "expected QUANTITY.METRIC OP NUMBER"),
        ("rack_forse.nrmse > 1", "unknown quantity 'rack_forse'; did you mean 'rack_force'"),
        ("rack_force.nrsme > 1", "unknown metric 'nrsme'; did you mean 'nrmse'"),
        ("rack_force.nrmse > five", "'five' is not a number"),
        ("rack_force.nrmse > nan", "NaN"),
    ],
)
def test_bad_gates_are_usage_errors(text, message):
    with pytest.raises(GateError, match=message) as info:
        parse_gate(text)
    assert info.value.exit_code == EXIT_USAGE
    assert "\n" not in str(info.value)


def test_missing_reference_fails_with_the_reason():
    res = evaluate_gate(parse_gate("shaft_velocity.rmse > 0.05"), _result())
    assert res.failed and res.value is None
    assert "cannot check" in res.message and "no motor_velocity channel" in res.message


def test_undefined_metric_fails():
    res = evaluate_gate(parse_gate("driver_torque.convergence_s > 1"), _result())
    assert res.failed and "never converged" in res.message


def test_segment_gates():
    ok, bad = evaluate_gates([parse_gate("rack_force.nrmse > 0.05"), parse_gate("rack_force.nrmse@hold > 0.05")],
                             _result())
    assert not ok.failed and bad.failed and bad.value == 0.08
    missing = evaluate_gate(parse_gate("rack_force.nrmse@hodl > 0.05"), _result())
    assert missing.failed and "no segment 'hodl'; did you mean 'hold'" in missing.message


def test_gate_result_json():
    d = evaluate_gate(parse_gate("rack_force.rmse >= 10"), _result()).to_dict()
    assert d == {"gate": "rack_force.rmse >= 10", "key": "rack_force.rmse", "op": ">=", "threshold": 10.0,
                 "value": 10.0, "failed": True, "message": d["message"]}


@settings(max_examples=100, deadline=None)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), st.sampled_from(["<", ">"]))
def test_a_gate_and_its_complement(threshold, op):
    # "x > a" and "x <= a" never both fail or both pass.
    other = {"<": ">=", ">": "<="}[op]
    r = _result()
    a = evaluate_gate(parse_gate(f"rack_force.bias {op} {threshold!r}"), r)
    b = evaluate_gate(parse_gate(f"rack_force.bias {other} {threshold!r}"), r)
    assert a.failed != b.failed
