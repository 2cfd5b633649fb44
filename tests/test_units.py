"""Units: every spelling converts by its exact factor, wrong units are named errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.errors import UnitError
from epslog.units import CHANNEL_DIMENSIONS, UNITS, from_si, parse_unit, same_unit, to_si, unit_for_channel

# (spelling, value in that unit, the same quantity in SI) from first principles
CASES = [
    ("rad", 1.0, 1.0),
    ("deg", 180.0, math.pi),
    ("°", 90.0, math.pi / 2),
    ("rad/s", 2.0, 2.0),
    ("deg/s", 360.0, 2 * math.pi),
    ("rpm", 60.0, 2 * math.pi),  # one revolution a second
    ("1/min", 30.0, math.pi),
    ("U/min", 60.0, 2 * math.pi),
    ("rev/s", 1.0, 2 * math.pi),
    ("Nm", 3.0, 3.0),
    ("N·m", 3.0, 3.0),
    ("mNm", 1500.0, 1.5),
    ("Ncm", 250.0, 2.5),
    ("kNm", 0.002, 2.0),
    ("N", 10.0, 10.0),
    ("kN", 1.5, 1500.0),
    ("daN", 2.0, 20.0),
    ("s", 1.25, 1.25),
    ("ms", 1250.0, 1.25),
    ("us", 2.5e6, 2.5),
    ("µs", 1e6, 1.0),
    ("ns", 3e9, 3.0),
    ("[deg/s]", 180.0, math.pi),
    (" (kN) ", 1.0, 1000.0),
]


@pytest.mark.parametrize("text, value, si", CASES)
def test_each_unit_converts_by_its_factor(text, value, si):
    unit = parse_unit(text)
    got = to_si(np.array([value, -value, 0.0]), unit)
    np.testing.assert_allclose(got, [si, -si, 0.0], rtol=1e-15, atol=0)


def test_the_required_units_are_all_there():
    for name in ("rad", "deg", "rad/s", "deg/s", "rpm", "Nm", "mNm", "N", "kN", "s", "ms", "us", "ns"):
        assert parse_unit(name).name == name


def test_decimal_submultiples_divide_exactly():
    # 974.443 ms is the double nearest 0.974443 s (1e-3 * 974.443 is not)
    ms = np.array([974.443, 1.1, 0.3])
    np.testing.assert_array_equal(to_si(ms, parse_unit("ms")), [0.974443, 0.0011, 0.0003])
    assert 974.443 * 1e-3 != 0.974443  # why it matters


def test_calibration_comes_before_the_unit():
    # a raw CAN signal: 0.1 deg/s per bit, offset -3276.8 deg/s
    raw = np.array([32768.0, 32778.0])
    got = to_si(raw, parse_unit("deg/s"), scale=0.1, offset=-3276.8)
    np.testing.assert_allclose(got, [0.0, math.pi / 180], atol=1e-12)


def test_unknown_unit_names_the_nearest():
    with pytest.raises(UnitError, match=r"map.toml: unknown unit 'degs'; did you mean 'deg/s'"):
        parse_unit("degs", where="map.toml")
    with pytest.raises(UnitError, match="unknown unit 'furlong'"):
        parse_unit("furlong")


def test_wrong_dimension_names_unit_and_channel():
    with pytest.raises(UnitError) as err:
        unit_for_channel("kN", "wheel_velocity", where="log.csv, column 'SWA'")
    msg = str(err.value)
    assert "'kN'" in msg and "'wheel_velocity'" in msg and "force" in msg and "angular velocity" in msg
    assert msg.startswith("log.csv, column 'SWA': ")
    with pytest.raises(UnitError, match="channel 'time'"):
        unit_for_channel("deg", "time")


def test_case_is_kept_where_it_means_something():
    assert parse_unit("RPM").name == "rpm"
    assert parse_unit("NM").name == "Nm"
    with pytest.raises(UnitError):
        parse_unit("MS")  # megasiemens, not milliseconds
    with pytest.raises(UnitError):
        parse_unit("MN")  # meganewton, not millinewton


def test_every_channel_has_a_dimension_with_an_si_unit():
    for channel, dim in CHANNEL_DIMENSIONS.items():
        assert any(u.dimension == dim and u.scale == 1.0 for u in UNITS.values()), channel


def test_same_unit():
    assert same_unit("deg/s", "°/s")
    assert same_unit("", None)
    assert not same_unit("deg", "rad")
    assert not same_unit("Nm", "")


@settings(max_examples=200, deadline=None)
@given(value=st.floats(-1e9, 1e9, allow_nan=False), name=st.sampled_from(sorted(UNITS)))
def test_from_si_inverts_to_si(value, name):
    unit = UNITS[name]
    back = to_si(from_si(np.array([value]), unit), unit)[0]
    assert back == pytest.approx(value, rel=4e-16, abs=1e-300)
