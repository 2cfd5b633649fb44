"""The format-specific reading options: each one FormatOption entry, wired into ReadOptions, the formats and the CLI."""

from __future__ import annotations

import pickle
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from epslog.cli import cli, log_read_options
from epslog.errors import EpslogError
from epslog.io import registry
from epslog.io.options import FORMAT_OPTIONS, OPTION_NAMES, CommonOptions, FormatOption, ReadOptions, options_class
from epslog.io.registry import FORMATS, Format, format_named

FIELDS = [o for o in FORMAT_OPTIONS if o.field]


def test_every_declared_field_is_a_read_options_field_with_its_default():
    common = [f.name for f in fields(CommonOptions)]
    assert OPTION_NAMES == (*common, *(o.name for o in FIELDS))
    defaults = ReadOptions()
    for option in FIELDS:
        assert getattr(defaults, option.name) == option.default, option.name
        assert not option.given(getattr(defaults, option.name)), option.name
    assert "time" not in OPTION_NAMES  # the mapping's entry: declared, no field


@pytest.mark.parametrize("command", ["estimate", "validate", "info"])
def test_every_declared_field_is_a_flag_of_the_commands_that_read(command):
    params = {p.name: p for p in cli.commands[command].params}
    for option in FIELDS:
        assert option.flag is not None, f"{option.name} has no flag"
        param = params[option.name]
        assert param.opts == [option.flag]
        assert param.metavar == option.metavar and param.multiple == option.multiple
        assert param.help == option.help
        assert isinstance(param.type, click.Path) == option.file


def _probe():
    """A command with the reading options that keeps the ReadOptions it gets."""
    got = []

    @click.command()
    @log_read_options
    def probe(read):
        got.append(read)

    return probe, got


def test_the_flags_reach_read_options_by_field_name():
    probe, got = _probe()
    args = ["--time-source", "header", "--comment", "", "--dbc", "a.dbc", "--dbc", "b.dbc", "--can-channel", " 2 "]
    assert CliRunner().invoke(probe, args).exit_code == 0
    assert CliRunner().invoke(probe, []).exit_code == 0
    assert got == [ReadOptions(time_source="header", comment=None, dbc=("a.dbc", "b.dbc"), can_channel=2), ReadOptions()]
    res = CliRunner().invoke(probe, ["--comment", "1"])
    assert res.exit_code == 3
    assert res.output == "Error: the comment marker must not start like a number, got '1'\n"


def test_read_options_stay_a_frozen_value():
    opts = ReadOptions(time_source="header", dbc=("a.dbc",), can_channel="1", comment=None)
    assert opts.dbc == (Path("a.dbc"),) and opts.can_channel == 1 and opts.comment is None
    copy = pickle.loads(pickle.dumps(opts))
    assert type(copy) is ReadOptions and copy == opts and hash(copy) == hash(opts)
    assert replace(opts, rate=5.0) == ReadOptions(rate=5.0, time_source="header", dbc="a.dbc", can_channel=1, comment=None)
    assert replace(opts, can_channel="can0") != opts
    with pytest.raises(EpslogError, match="the CAN channel must be a bus number or name, got ' '"):
        replace(opts, can_channel=" ")


def test_a_format_naming_an_unknown_option_is_refused():
    entry = {"name": "x", "display": "X", "suffixes": (".x",), "opener": "m:f", "describer": "m:g"}
    with pytest.raises(ValueError, match="format 'x': unknown reading option 'tdms_time'"):
        Format(**entry, takes=frozenset({"tdms_time"}))
    with pytest.raises(ValueError, match="format 'x': unknown reading option 'tdms_time'"):
        Format(**entry, refusals={"tdms_time": "X files are not TDMS"})
    with pytest.raises(ValueError, match="format 'x': option 'dbc' is both taken and refused"):
        Format(**entry, takes=frozenset({"dbc"}), refusals={"dbc": "no frames"})


def test_an_option_no_format_takes_fails_the_registry_import():
    code = (
        "import epslog.io.options as o\n"
        "o.FORMAT_OPTIONS += (o.FormatOption(name='tdms_time', annotation='str | None', doc='d', text='t'),)\n"
        "try:\n    import epslog.io.registry\nexcept ValueError as exc:\n    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "no log format takes the reading option 'tdms_time'"


def test_a_declaration_checks_itself():
    with pytest.raises(ValueError, match="a field needs its annotation, doc and text"):
        FormatOption(name="tdms_time", annotation="str | None", doc="d")
    with pytest.raises(ValueError, match="the flag must start with '--' and have a help text"):
        FormatOption(name="tdms_time", annotation="str | None", doc="d", text="t", flag="-t", help="h")
    with pytest.raises(ValueError, match="no field is the mapping's"):
        FormatOption(name="tdms_time", field=False)
    with pytest.raises(ValueError, match="format option 'dbc' is declared twice"):
        options_class((*FORMAT_OPTIONS, FORMAT_OPTIONS[-2]))
    with pytest.raises(ValueError, match="format option 'rate' is declared twice"):
        options_class((FormatOption(name="rate", annotation="float", doc="d", text="t"),))


def _time_channel(value):
    if value is not None and (not isinstance(value, str) or not value.strip()):
        raise EpslogError(f"the TDMS time channel must be a channel name, got {value!r}")
    return value if value is None else value.strip()


#: An option added the way a new one would be: one entry.
TDMS_TIME = FormatOption(
    name="tdms_time", annotation="str | None", check=_time_channel, text="a TDMS time channel",
    doc="TDMS only: the channel that times each group.", flag="--tdms-time", metavar="CHANNEL",
    help="TDMS: the channel that times each group.",
)  # fmt: skip


def test_a_new_declaration_is_a_field_checked_and_documented():
    extended = options_class((*FORMAT_OPTIONS, TDMS_TIME), name="ExtendedOptions")
    assert [f.name for f in fields(extended)] == [*OPTION_NAMES, "tdms_time"]
    opts = extended(tdms_time=" t0 ", dbc="a.dbc")
    assert opts.tdms_time == "t0" and opts.dbc == (Path("a.dbc"),)
    assert extended().tdms_time is None and replace(opts, rate=10.0).tdms_time == "t0"
    with pytest.raises(EpslogError, match="the TDMS time channel must be a channel name, got ''"):
        extended(tdms_time="")
    assert "    tdms_time : str | None\n        TDMS only: the channel that times each group.\n" in extended.__doc__
    with pytest.raises(TypeError):
        ReadOptions(tdms_time="t0")  # the class built from FORMAT_OPTIONS is untouched


@pytest.fixture
def with_tdms(monkeypatch):
    """The registry with :data:`TDMS_TIME` declared and two formats that take it; the options class that has it."""
    monkeypatch.setattr(registry, "FORMAT_OPTIONS", (*FORMAT_OPTIONS, TDMS_TIME))
    entry = {"opener": "m:f", "describer": "m:g", "takes": frozenset({"tdms_time"})}
    tdms = Format(name="tdms", display="TDMS", suffixes=(".tdms",), **entry)
    index = Format(name="tdms_index", display="TDMS index", suffixes=(".tdms_index",), **entry)
    monkeypatch.setattr(registry, "FORMATS", (*FORMATS, tdms, index))
    return tdms, options_class(registry.FORMAT_OPTIONS, name="ExtendedOptions")


def test_a_new_declaration_is_refused_by_the_formats_that_do_not_take_it(with_tdms, tmp_path):
    tdms, extended = with_tdms
    path = tmp_path / "log.csv"
    with pytest.raises(EpslogError) as err:
        format_named("csv").check_options(path, extended(tdms_time="t0"), None)
    assert str(err.value) == f"{path}: a TDMS time channel applies to TDMS and TDMS index files; CSV files do not take it"
    timed = Format(name="y", display="Y", suffixes=(".y",), opener="m:f", describer="m:g",
                   refusals={"tdms_time": "Y files are timed by their row number"})  # fmt: skip
    with pytest.raises(EpslogError, match=r"applies to TDMS and TDMS index files; Y files are timed by their row number$"):
        timed.check_options(path, extended(tdms_time="t0"), None)
    format_named("csv").check_options(path, extended(), None)  # not given: nothing to refuse


def test_a_new_declaration_is_taken_by_the_formats_that_name_it(with_tdms, tmp_path):
    tdms, extended = with_tdms
    tdms.check_options(tmp_path / "log.tdms", extended(tdms_time="t0"), None)
    with pytest.raises(EpslogError, match="a DBC applies to MDF, BLF, ASC, candump and TRC files; "):
        tdms.check_options(tmp_path / "log.tdms", extended(tdms_time="t0", dbc="a.dbc"), None)
