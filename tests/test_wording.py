"""Messages read as written English: articles by sound."""

import pytest

from epslog.errors import a_or_an


@pytest.mark.parametrize("word, expected", [
    ("ASC", "an ASC"), ("BLF", "a BLF"), ("MCAP", "an MCAP"), ("TRC", "a TRC"), ("MDF", "an MDF"),
    ("candump", "a candump"), ("attachment", "an attachment"), ("chunk", "a chunk"), ("ROS 2 bag", "a ROS 2 bag"),
])  # fmt: skip
def test_a_or_an(word, expected):
    assert a_or_an(word) == expected


def test_a_trace_without_a_dbc_is_named_with_its_article(tmp_path):
    from pathlib import Path

    from click.testing import CliRunner

    from epslog.cli import cli

    asc = Path(__file__).resolve().parent.parent / "sample_logs" / "formats" / "can.asc"
    r = CliRunner().invoke(cli, ["info", str(asc)])
    assert "an ASC trace" in r.output and "a ASC" not in r.output
