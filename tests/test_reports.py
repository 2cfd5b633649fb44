"""Batch reports: JSON, Markdown, JUnit XML (read back by junitparser), self-contained HTML."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import numpy as np
import pytest
from junitparser import Error, Failure, JUnitXml, Skipped

from epslog.batch.reports import _nice_ticks, _x, render_html, render_markdown, svg_plot, write_report
from epslog.batch.run import run_batch
from epslog.batch.settings import BatchSettings
from epslog.errors import OptionError, OutputError
from epslog.validation.gates import parse_gate

GATES = ["rack_force.nrmse > 0.5", "driver_torque.rmse > 0.001"]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("reports")
    simulate_file(d / "a.parquet", scenario="paper", seed=1, duration=3.0)
    simulate_file(d / "we|ird.csv", scenario="parking", seed=2, duration=2.0)
    (d / "bad.csv").write_text("time,wheel_velocity\n0.0,1.0\n")
    first = run_batch([d / "a.parquet", d / "we|ird.csv"], settings=BatchSettings(jobs=1))
    data = first.to_dict()
    data["logs"][0]["result"]["quantities"]["rack_force"]["rmse"] /= 2  # the baseline was better
    (d / "old.json").write_text(json.dumps(data))
    settings = BatchSettings(jobs=1, gates=[parse_gate(g) for g in GATES], baseline=d / "old.json")
    result = run_batch([d / "a.parquet", d / "we|ird.csv", d / "bad.csv"], settings=settings)
    return d, result


def test_json_report(batch, tmp_path):
    d, result = batch
    path = write_report(tmp_path / "r.json", result)

    def no_nan(x):
        raise AssertionError(f"non-standard JSON constant {x}")

    data = json.loads(path.read_text(), parse_constant=no_nan)
    assert data["exit_code"] == 3 == result.exit_code
    assert [entry["status"] for entry in data["logs"]] == ["failed", "failed", "error"]
    assert data["logs"][0]["result"]["quantities"]["rack_force"]["rmse"] == result.outcomes[0].result.quantities[
        "rack_force"].rmse
    assert data["baseline"]["regressions"][0]["key"] == "rack_force.rmse"
    assert data["gates"] == GATES


def test_markdown_report(batch, tmp_path):
    d, result = batch
    text = write_report(tmp_path / "r.md", result).read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `")][:3]  # then the regressions table
    assert text.count("| `") == 4
    assert len(rows) == 3 and all(r.count(" | ") == 5 for r in rows)  # pipes in names are escaped
    assert "we\\|ird.csv" in text
    assert "| FAIL |" in rows[0] and "| ERROR |" in rows[2]
    rmse = result.outcomes[0].result.quantities["rack_force"].rmse
    assert f"{rmse:.4g}" in rows[0]
    assert "### Failed gates" in text and "driver_torque.rmse > 0.001" in text
    assert "### Errors" in text and "missing required channel" in text
    assert "**1 regressions**" in text
    assert text == render_markdown(result)


def test_junit_report_parsed_by_junitparser(batch, tmp_path):
    d, result = batch
    path = write_report(tmp_path / "r.xml", result)
    xml = JUnitXml.fromfile(str(path))
    suites = list(xml)
    assert len(suites) == 1
    cases = list(suites[0])
    # Per log: validate, one per gate, baseline.
    assert len(cases) == 3 * (1 + len(GATES) + 1)
    by = {(c.classname, c.name): c for c in cases}
    a = str(d / "a.parquet")
    assert by[(a, "validate")].is_passed
    assert by[(a, "fail-if rack_force.nrmse > 0.5")].is_passed
    failed = by[(a, "fail-if driver_torque.rmse > 0.001")]
    assert isinstance(failed.result[0], Failure) and "driver_torque.rmse =" in failed.result[0].message
    base = by[(a, "baseline")]
    assert isinstance(base.result[0], Failure) and "rack_force: rmse grew 100 % (" in base.result[0].text
    assert by[(str(d / "we|ird.csv"), "baseline")].is_passed
    bad = str(d / "bad.csv")
    assert isinstance(by[(bad, "validate")].result[0], Error)
    assert isinstance(by[(bad, "fail-if rack_force.nrmse > 0.5")].result[0], Skipped)
    suite = suites[0]
    assert (suite.tests, suite.failures, suite.errors, suite.skipped) == (12, 3, 1, 3)
    # Structure, by the standard library.
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites" and root.attrib["tests"] == "12"
    assert [c.tag for c in root] == ["testsuite"]
    assert root.find("testsuite/properties/property[@name='method']").attrib["value"] == "implicit"
    assert "rack_force" in root.find("testsuite/testcase/system-out").text


class _Collector(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_junit_text_keeps_exactly_the_xml_characters():
    # XML 1.0, production [2]: Char ::= #x9 | #xA | #xD | [#x20-#xD7FF] | [#xE000-#xFFFD] | [#x10000-#x10FFFF]
    def is_char(c: int) -> bool:
        return c in (0x9, 0xA, 0xD) or 0x20 <= c <= 0xD7FF or 0xE000 <= c <= 0xFFFD or 0x10000 <= c <= 0x10FFFF

    every = "".join(map(chr, range(0x110000)))
    assert _x(every) == "".join(ch for ch in every if is_char(ord(ch)))


def test_html_report_is_self_contained(batch, tmp_path):
    d, result = batch
    text = write_report(tmp_path / "r.html", result).read_text()
    p = _Collector()
    p.feed(text)
    tags = [t for t, _ in p.tags]
    for banned in ("script", "link", "img", "iframe", "object", "embed"):
        assert banned not in tags
    for tag, attrs in p.tags:
        for value in attrs.values():
            assert "//" not in (value or ""), (tag, attrs)
            assert not (value or "").startswith("data:")
    assert "http" not in text and "url(" not in text and "@import" not in text
    # A plot of estimate against reference (and of the error) per quantity of each processed log.
    n_plots = sum(len(o.result.traces) for o in result.outcomes if o.result is not None)
    assert tags.count("svg") == 2 * n_plots
    assert tags.count("polyline") >= 3 * n_plots
    assert "missing required channel" in text
    assert "we|ird.csv" in text and "<td>FAIL" not in text  # the status cell has a class
    assert text == render_html(result)


def test_svg_plot_maps_the_data_into_the_frame():
    t = np.linspace(0.0, 10.0, 101)
    svg = svg_plot(t, [("a", np.sin(t), "#000", 1.0)], title="t <&>", ylabel="y [N]", width=400, height=200)
    assert "t &lt;&amp;&gt;" in svg
    pts = svg.split('points="')[1].split('"')[0].split()
    xs = [float(p.split(",")[0]) for p in pts]
    ys = [float(p.split(",")[1]) for p in pts]
    assert len(pts) == 101
    assert xs[0] == pytest.approx(64.0) and xs[-1] == pytest.approx(400 - 14)
    assert min(ys) > 26 and max(ys) < 200 - 36  # inside the frame, with a margin
    i = int(np.argmax(np.sin(t)))
    assert ys[i] == pytest.approx(min(ys))  # larger values higher up


def test_nice_ticks():
    assert _nice_ticks(0.0, 10.0) == [0, 2, 4, 6, 8, 10]
    ticks = _nice_ticks(-0.37, 1.42)
    assert all(-0.37 <= v <= 1.42 for v in ticks) and 4 <= len(ticks) <= 10
    steps = np.diff(ticks)
    np.testing.assert_allclose(steps, steps[0])


def test_report_errors_leave_nothing_behind(batch, tmp_path, monkeypatch):
    d, result = batch
    with pytest.raises(OptionError, match="unknown report format '.pdf'"):
        write_report(tmp_path / "r.pdf", result)
    with pytest.raises(OutputError, match="does not exist") as info:
        write_report(tmp_path / "no" / "r.json", result)
    assert info.value.exit_code == 4
    # Never over an input.
    copy = tmp_path / "a.md"  # an input with a report's suffix
    shutil.copy(d / "a.parquet", copy)
    result.outcomes[0].path, old = str(copy), result.outcomes[0].path
    try:
        before = copy.read_bytes()
        with pytest.raises(OutputError, match="refusing to overwrite the input"):
            write_report(tmp_path / "a.md", result)
        assert copy.read_bytes() == before
    finally:
        result.outcomes[0].path = old
    # A failure while writing keeps the previous report and leaves no temporary file.
    target = tmp_path / "keep.md"
    target.write_text("previous")

    def boom(self, *a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(type(target), "write_text", boom)
    with pytest.raises(OutputError, match="No space left on device"):
        write_report(target, result)
    monkeypatch.undo()
    assert target.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "keep.md"]


HOSTILE = ["a`![pixel](https:evil.example)`.csv", "<img src=x onerror=alert(1)>.csv", "``x``|[l](http:e.x).csv"]


def test_markdown_renders_names_and_messages_as_the_text_they_are(tmp_path):
    from markdown_it import MarkdownIt

    from epslog.sim.files import simulate_file

    simulate_file(tmp_path / HOSTILE[0], scenario="parking", seed=2, duration=2.0)
    (tmp_path / HOSTILE[1]).write_text("time,wheel_velocity\n0.0,1.0\n")  # an error: its message names the file
    (tmp_path / HOSTILE[2]).write_text("time,wheel_velocity\n0.0,1.0\n")
    result = run_batch([tmp_path / name for name in HOSTILE], settings=BatchSettings(jobs=1))
    html = MarkdownIt("commonmark").enable("table").render(render_markdown(result))
    assert "<img" not in html and "<a " not in html  # no image, no link, no raw HTML made of a name
    text = html.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&").replace("&quot;", '"')
    for name in HOSTILE:  # each shown as itself in a code span of the table, and in the errors' text
        assert f"<code>{tmp_path / name}</code>" in text, name
    assert text.count("<tr>") == 1 + len(HOSTILE)  # no row split by a pipe in a name
