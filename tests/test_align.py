"""Alignment onto one time base: shared clocks, multi-rate interpolation, spans, gaps, bad timestamps, fills."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.align import Clock, Series, align
from epslog.errors import DataError, EpslogError, EpslogWarning, OptionError
from epslog.observers.run import estimate


def clock(t, label="column 'time'"):
    return Clock(time=np.asarray(t, dtype=float), label=label)


def req(name, values, c, **kw):
    return Series(name, np.asarray(values, dtype=float), c, required=True, **kw)


def three(c1, c2=None, c3=None, f=np.sin, g=np.cos, h=lambda t: 0.1 * t):
    c2, c3 = c2 or c1, c3 or c1
    return [req("wheel_velocity", f(c1.time), c1), req("torsion_bar_torque", g(c2.time), c2),
            req("motor_torque", h(c3.time), c3)]  # fmt: skip


def test_one_clock_keeps_the_samples_as_they_are():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 500))  # irregular sampling is fine
    c = clock(t)
    log = align(three(c), source="x")
    np.testing.assert_array_equal(log.time, t)
    np.testing.assert_array_equal(log["wheel_velocity"], np.sin(t))
    assert log.restarts == ()
    assert log.metadata["time_base"]["mode"] == "shared"
    json.dumps(log.metadata)  # serialisable


def test_multi_rate_interpolates_linearly_onto_wheel_velocity():
    fast = clock(np.arange(0, 2.0001, 1e-3), "topic '/a'")
    slow = clock(np.arange(0.0005, 2.0001, 4e-3), "topic '/b'")
    log = align(three(fast, slow, slow), source="x")
    # the common span: from the slow clock's first sample to its last
    assert log.metadata["span"]["start"] == pytest.approx(slow.time[0])
    assert log.metadata["span"]["end"] == pytest.approx(slow.time[-1])
    assert log.time[0] >= slow.time[0] and log.time[-1] <= slow.time[-1]  # never extrapolated
    np.testing.assert_array_equal(log.time, fast.time[(fast.time >= slow.time[0]) & (fast.time <= slow.time[-1])])
    np.testing.assert_array_equal(log["wheel_velocity"], np.sin(log.time))
    np.testing.assert_allclose(log["torsion_bar_torque"], np.interp(log.time, slow.time, np.cos(slow.time)), rtol=0, atol=0)
    np.testing.assert_allclose(log["motor_torque"], 0.1 * log.time, rtol=1e-12)  # linear signals are exact
    assert log.metadata["sample_rates"]["torsion_bar_torque"] == pytest.approx(250.0)
    before, after = int(np.sum(fast.time < slow.time[0])), int(np.sum(fast.time > slow.time[-1]))
    assert before == 1 and after == 4
    assert log.metadata["span"]["trimmed_samples"]["wheel_velocity"] == [before, after]


def test_a_regular_rate_grid():
    a = clock(np.arange(0, 1.0005, 1e-3))
    b = clock(np.arange(0, 1.0005, 2e-3))
    log = align(three(a, b, b), source="x", rate=200.0)
    np.testing.assert_allclose(log.time, np.arange(201) / 200.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(log["motor_torque"], 0.1 * log.time, rtol=1e-12)
    assert log.metadata["time_base"] == {"mode": "rate", "rate_hz": 200.0, "samples": 201}


def test_channels_without_common_span():
    a = clock(np.arange(0, 1, 1e-3))
    b = clock(np.arange(2, 3, 1e-3))
    with pytest.raises(DataError, match="do not overlap in time"):
        align(three(a, b), source="x")


def test_gaps_are_found_reported_and_restart_the_observers():
    t = np.arange(0, 3.0, 1e-3)
    t = np.concatenate([t[t < 1.0], t[t >= 1.5]])  # half a second missing in every channel
    c = clock(t)
    log = align(three(c), source="log.csv")
    i = int(np.searchsorted(t, 1.5))
    assert log.restarts == (i,)
    (gap,) = log.metadata["gaps"]
    assert gap["start"] == pytest.approx(0.999) and gap["end"] == pytest.approx(1.5)
    assert gap["duration"] == pytest.approx(0.501)


def test_a_gap_in_one_topic_drops_the_instants_inside_it():
    fast = clock(np.arange(0, 2.0, 1e-3))
    ts = np.arange(0, 2.0, 2e-3)
    slow = clock(ts[(ts < 0.8) | (ts > 1.1)])
    log = align(three(fast, slow), source="x")
    inside = (log.time > slow.time[slow.time < 0.8][-1]) & (log.time < slow.time[slow.time > 1.1][0])
    assert not inside.any()  # nothing interpolated across the gap
    first_after = int(np.searchsorted(log.time, slow.time[slow.time > 1.1][0]))
    assert log.restarts == (first_after,)
    assert log.metadata["gaps"][0]["channels"] == ["torsion_bar_torque"]


def test_observers_restart_cleanly_after_a_gap(short_log, params):
    """The estimates after a gap equal those of the second piece run on its own."""
    keep = (short_log.time < 1.0) | (short_log.time > 1.6)
    t = short_log.time[keep]
    c = clock(t)
    series = [req(n, short_log[n][keep], c) for n in ("wheel_velocity", "torsion_bar_torque", "motor_torque")]
    log = align(series, source="x")
    (r,) = log.restarts
    whole = estimate(log, params)
    tail = align([req(s.name, s.values[r:], clock(t[r:])) for s in series], source="x")
    np.testing.assert_array_equal(whole.rack_force[r:], estimate(tail, params).rack_force)
    np.testing.assert_array_equal(whole.driver_torque[r:], estimate(tail, params).driver_torque)


@pytest.mark.parametrize(
    "t, message",
    [
        ([0.0, 0.001, 0.001, 0.002], "duplicate timestamp at row 3"),
        ([0.0, 0.002, 0.001, 0.003], "time goes backwards at row 3"),
        ([0.0, np.nan, 0.002], "row 2: nan is not a finite time"),
    ],
)
def test_bad_timestamps_name_the_first_rows(t, message):
    c = clock(t)
    with pytest.raises(DataError, match=message) as err:
        align(three(c), source="log.csv")
    assert str(err.value).startswith("log.csv: column 'time'")


def test_sorting_on_request_warns_and_sorts():
    t = np.array([0.0, 0.001, 0.003, 0.002, 0.004, 0.004, 0.005])
    v = np.arange(t.size, dtype=float)
    c = clock(t)
    series = [req("wheel_velocity", v, c), req("torsion_bar_torque", v, c), req("motor_torque", v, c)]
    with pytest.warns(EpslogWarning, match=r"1 samples with a duplicate timestamp dropped.*first at row 6") as rec:
        log = align(series, source="log.csv", sort=True)
    assert len(rec) == 1  # one warning for the one clock, not one a channel
    assert "2 samples out of time order (first at row 4) sorted" in str(rec[0].message)
    np.testing.assert_array_equal(log.time, [0.0, 0.001, 0.002, 0.003, 0.004, 0.005])
    np.testing.assert_array_equal(log["wheel_velocity"], [0, 1, 3, 2, 4, 6])  # the first of the duplicates kept
    assert log.metadata["sorted"]["column 'time'"] == {"reordered": 2, "dropped_duplicates": 1}
    assert log.metadata["warnings"] == [str(rec[0].message)]


def test_nan_in_a_required_channel_names_channel_and_row():
    t = np.arange(10) * 1e-3
    v = np.sin(t)
    v[[4, 7]] = np.nan
    c = Clock(time=t, label="column 'time'", where=lambda i: f"row {i + 1} (line {i + 2})")
    series = [req("wheel_velocity", np.ones(10), c), req("torsion_bar_torque", v, c, label="column 'TBT'"),
              req("motor_torque", np.ones(10), c)]  # fmt: skip
    with pytest.raises(DataError) as err:
        align(series, source="log.csv")
    assert str(err.value).startswith(
        "log.csv: channel 'torsion_bar_torque' (column 'TBT'), row 5 (line 6): missing value (2 non-finite values in all"
    )
    v2 = np.ones(10)
    v2[3] = np.inf
    series[1] = req("torsion_bar_torque", v2, c)
    with pytest.raises(DataError, match=r"channel 'torsion_bar_torque', row 4 \(line 5\): inf"):
        align(series, source="log.csv")


def test_nan_in_an_optional_channel_is_kept():
    c = clock(np.arange(5) * 1e-3)
    series = three(c) + [Series("rack_force", np.array([1.0, np.nan, 3.0, 4.0, 5.0]), c)]
    log = align(series, source="x")
    assert np.isnan(log["rack_force"][1])


def test_fill_interpolate_and_hold():
    t = np.arange(10) * 1e-3
    v = 2.0 * t
    v[[3, 4]] = np.nan
    v[0] = np.nan  # a leading hole shortens the span instead of being invented
    c = clock(t)
    ones = req("wheel_velocity", np.ones(10), c)
    mt = req("motor_torque", np.ones(10), c)
    log = align([ones, req("torsion_bar_torque", v, c), mt], source="x", fill="interpolate")
    np.testing.assert_allclose(log["torsion_bar_torque"], 2.0 * log.time, rtol=1e-12)
    assert log.time[0] == t[1]
    assert log.metadata["filled"] == {"torsion_bar_torque": 3}
    log = align([ones, req("torsion_bar_torque", v, c), mt], source="x", fill="hold")
    np.testing.assert_array_equal(log["torsion_bar_torque"][:5], [2e-3, 4e-3, 4e-3, 4e-3, 1e-2])


def test_bad_options():
    c = clock([0.0, 1.0])
    with pytest.raises(EpslogError, match="unknown fill policy 'zero'"):
        align(three(c), source="x", fill="zero")
    for rate in (-1.0, 0.0, 0.5, 2e6, float("nan"), float("inf")):
        with pytest.raises(OptionError, match="rate must be between 1 Hz and 1e\\+06 Hz"):
            align(three(c), source="x", rate=rate)


@settings(max_examples=40, deadline=None)
@given(
    n_fast=st.integers(20, 200),
    ratio=st.integers(2, 7),
    slope=st.floats(-100, 100),
    offset=st.floats(-10, 10),
)
def test_linear_signals_survive_any_rate_ratio(n_fast, ratio, slope, offset):
    """Linear interpolation reproduces a linear signal wherever it is evaluated."""
    fast = clock(np.arange(n_fast) * 1e-3)
    slow = clock(np.arange(0, n_fast, ratio) * 1e-3)
    lin = lambda t: slope * t + offset  # noqa: E731
    log = align(three(fast, slow, slow, g=lin), source="x")
    np.testing.assert_allclose(log["torsion_bar_torque"], lin(log.time), rtol=1e-9, atol=1e-9)
    assert log.time[-1] <= slow.time[-1]
