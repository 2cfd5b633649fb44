"""Batch reports: JSON, Markdown, JUnit XML (read back by junitparser), self-contained HTML."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import numpy as np
import pytest
from junitparser import Error, Failure, JUnitXml, Skipped

from epslog.batch.reports import _x, render_html, render_markdown, write_report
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


def _plots(text: str) -> list[dict]:
    """The data of every plot of an HTML report."""
    import re

    return [json.loads(m.replace("<\\/", "</")) for m in re.findall(r'<script type="application/json">(.*?)</script>',
                                                                     text, re.S)]  # fmt: skip


def test_html_report_is_self_contained(batch, tmp_path):
    d, result = batch
    text = write_report(tmp_path / "r.html", result).read_text()
    p = _Collector()
    p.feed(text)
    tags = [t for t, _ in p.tags]
    for banned in ("link", "img", "iframe", "object", "embed"):
        assert banned not in tags
    for tag, attrs in p.tags:
        assert not (tag == "script" and "src" in attrs), attrs  # every script inline
        for value in attrs.values():
            assert "//" not in (value or ""), (tag, attrs)
            assert not (value or "").startswith("data:")
    # "http" only in the vendored library's banner, which names where it comes from
    assert text.count("http") == 1 and "/*! https://github.com/leeoniya/uPlot (v1.6.32) */" in text
    assert "url(" not in text and "@import" not in text and "fetch(" not in text and "XMLHttpRequest" not in text
    # Two plots per quantity of each processed log: estimate against reference, and the error with its band.
    n_plots = sum(len(o.result.traces) for o in result.outcomes if o.result is not None)
    plots = _plots(text)
    fed = [p for p in plots if p["title"].startswith(("inputs:", "adaptive gain"))]
    n_logs = sum(1 for o in result.outcomes if o.result is not None)
    assert len(fed) == 3 * n_logs  # y1; y2 and T_m; k5 (the default method has the gain)
    assert len(plots) - len(fed) == 2 * n_plots and len(plots) == text.count('<div class="plot" data-pending>')
    assert "missing required channel" in text
    assert "we|ird.csv" in text and "<td>FAIL" not in text  # the status cell has a class
    assert text == render_html(result)


def test_html_plots_hold_the_traces(batch):
    d, result = batch
    plots = _plots(render_html(result))
    o = result.outcomes[0]
    q, tr = next(iter(o.result.traces.items()))
    signals, error = plots[0], plots[1]
    assert signals["title"].startswith(f"{q}: estimate against")
    np.testing.assert_allclose(signals["x"], tr.time, rtol=1e-9)
    np.testing.assert_allclose(signals["series"][0]["values"], tr.reference, rtol=1e-6)
    np.testing.assert_allclose(signals["series"][1]["values"], tr.estimate, rtol=1e-6)
    err = np.asarray(error["series"][0]["values"], dtype=float)
    np.testing.assert_allclose(err, tr.estimate - tr.reference, rtol=1e-6, atol=1e-12)
    m = o.result.quantities[q]
    assert np.max(np.abs(err)) == pytest.approx(m.max_abs, rel=1e-6)  # the error plot spans the table's max_abs
    assert error["bands"] == [{"series": [2, 3], "fill": error["bands"][0]["fill"]}]  # the band shaded
    assert error["series"][1]["values"][0] == pytest.approx(m.band, rel=1e-6)
    assert {p["group"] for p in plots[: 2 * len(o.result.traces)]} == {"log0"}  # one log's plots linked


def test_html_sections_collapse_when_passed_and_shade_segments_and_hands_off(tmp_path):
    import re

    from epslog.references.settings import HandsOff, SensorSettings
    from epslog.sim.files import simulate_file
    from epslog.validation.settings import ValidationSettings

    simulate_file(tmp_path / "a.parquet", scenario="paper", seed=1, duration=3.0)
    simulate_file(tmp_path / "b.parquet", scenario="paper", seed=2, duration=3.0)
    settings = BatchSettings(jobs=1, gates=[parse_gate("rack_force.nrmse > 0.5")], validation=ValidationSettings(
        segments=["hold=1.5:2.5"], sensors=SensorSettings(hands_off=(HandsOff(start=0.2, end=0.8, log="b.parquet"),))))
    result = run_batch([tmp_path / "a.parquet", tmp_path / "b.parquet"], settings=settings)
    text = render_html(result)
    assert re.findall(r'<details class="log" id="log\d"( open)?>', text) == ["", ""]  # both passed: collapsed
    plots = _plots(text)
    a = [p for p in plots if p["group"] == "log0"]
    b = [p for p in plots if p["group"] == "log1"]
    for p in a:  # the segment (its samples' span)
        assert len(p["regions"]) == 1 and p["regions"][0][:2] == pytest.approx([1.5, 2.5], abs=2e-3)
    for p in b:  # and b's hands-off window
        assert sorted(r[:2] for r in p["regions"]) == [pytest.approx([0.2, 0.8]), pytest.approx([1.5, 2.5], abs=2e-3)]
    failing = run_batch([tmp_path / "a.parquet"], settings=BatchSettings(jobs=1, gates=[parse_gate("rack_force.nrmse > 0")]))
    assert '<details class="log" id="log0" open>' in render_html(failing)


def test_html_report_of_a_ten_minute_log_is_one_small_file(tmp_path):
    from epslog.sim.files import simulate_file

    simulate_file(tmp_path / "long.parquet", scenario="lane_change", seed=1, duration=600.0)
    path = write_report(tmp_path / "r.html", run_batch([tmp_path / "long.parquet"], settings=BatchSettings(jobs=1)))
    assert path.stat().st_size < 5e6
    assert len(_plots(path.read_text())) == 12 + 3  # two per quantity, and the inputs' and k5's


def test_html_input_plots_keep_the_inputs_extremes(tmp_path):
    from epslog.io import read_log
    from epslog.sim.files import simulate_file

    simulate_file(tmp_path / "a.parquet", scenario="lane_change", seed=1, duration=30.0)
    result = run_batch([tmp_path / "a.parquet"], settings=BatchSettings(jobs=1))
    r = result.outcomes[0].result
    log = read_log(tmp_path / "a.parquet")
    inside = (log.time >= r.window[0]) & (log.time <= r.window[1])
    plots = {p["title"]: p for p in _plots(render_html(result))}
    y1 = plots["inputs: y1, the steering-wheel velocity"]["series"][0]["values"]
    assert len(y1) <= 1002
    assert (min(y1), max(y1)) == pytest.approx((log["wheel_velocity"][inside].min(), log["wheel_velocity"][inside].max()))
    torque = plots["inputs: y2, the torsion-bar torque, and T_m, the motor torque"]["series"]
    assert [s["label"] for s in torque] == ["y2 torsion-bar torque", "T_m motor torque"]
    assert max(torque[1]["values"]) == pytest.approx(log["motor_torque"][inside].max())
    k5 = plots["adaptive gain k5 of observer C [rad^(1/2)/s^(3/2)] (from 0)"]
    assert k5["ymin"] == 0.0 and min(k5["series"][0]["values"]) > 0


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_the_page_script_draws_open_sections_and_links_their_axes(batch, tmp_path):
    """The page's own script run by node against a stand-in for the browser and uPlot (tests/js/page_harness.js):
    plots drawn for open sections only, then for a section opened; a zoom in one plot moves the log's others;
    the wheel zooms about the cursor; a double-click shows the whole window."""
    import re
    import subprocess
    from pathlib import Path

    text = render_html(batch[1])
    (tmp_path / "page.js").write_text(re.findall(r"<script>(.*?)</script>", text, re.S)[-1])
    sections = [{"open": bool(m.group(1)), "plots": [p.replace("<\\/", "</") for p in re.findall(
        r'<script type="application/json">(.*?)</script>', m.group(2), re.S)]}
        for m in re.finditer(r'<details class="log" id="log\d+"( open)?>(.*?)</details>', text, re.S)]  # fmt: skip
    harness = Path(__file__).parent / "js" / "page_harness.js"
    r = subprocess.run(["node", str(harness)], input=json.dumps({"script": str(tmp_path / "page.js"),
                       "sections": sections}), capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    opened = sum(len(s["plots"]) for s in sections if s["open"])
    assert out["built"] == opened and out["after_open"] == sum(len(s["plots"]) for s in sections)
    assert out["linked"] == [2, 3]
    a_min, a_max, b_min, b_max = out["wheel"]
    assert (a_min, a_max) == (b_min, b_max) and a_min > 2 and a_max < 3  # zoomed in about the middle
    assert a_max - a_min == pytest.approx(0.8)
    x = _plots(text)[0]["x"]
    assert out["reset"] == [x[0], x[-1], x[0], x[-1]]


#: Headless Chromium as a root user on a machine with no network starts only with these (no sandbox, nothing
#: fetched in the background).
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]  # fmt: skip

#: Keeps every plot the page makes in ``window.__plots`` (the vendored uPlot is a global ``var``, whose
#: assignment the setter sees), so that the test can read the plots' scales.
RECORD_PLOTS = """
Object.defineProperty(window, "uPlot", {configurable: true, get() { return undefined; }, set(U) {
  const made = window.__plots = [];
  const Recorded = function (opts, data, holder) { const u = new U(opts, data, holder); made.push(u); return u; };
  Object.assign(Recorded, U);
  Object.defineProperty(window, "uPlot", {value: Recorded, writable: true, configurable: true});
}});
"""


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium through playwright: its own download, else the system's; skipped where neither is."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        tried = []
        for path in (None, shutil.which("chromium"), shutil.which("chromium-browser"), shutil.which("google-chrome")):
            if path is None and tried:
                continue
            try:
                launched = pw.chromium.launch(executable_path=path, args=BROWSER_ARGS)
                break
            except Exception as exc:  # this browser is not installed or does not start
                tried.append(f"{path or 'playwright'}: {str(exc).splitlines()[0]}")
        else:
            pytest.skip("no headless browser: " + "; ".join(tried))
        yield launched
        launched.close()


def test_the_page_in_a_real_browser_zooms_pans_and_resets_one_logs_plots_together(batch, tmp_path, browser):
    """The report in headless Chromium: plots as wide as the window; wheel zoom about the cursor, drag-select
    zoom, shift-drag pan and double-click reset, each moving every plot of the log; live legend values; a
    collapsed section drawn when opened."""
    path = write_report(tmp_path / "r.html", batch[1])
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.add_init_script(RECORD_PLOTS)
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(path.as_uri())
    page.wait_for_function("window.__plots && window.__plots.length > 0")
    assert page.eval_on_selector(".uplot", "e => e.getBoundingClientRect().width") > 1000  # as wide as the window
    ranges = """() => { const a = window.__plots[0];
        return window.__plots.filter(u => u.cursor.sync.key === a.cursor.sync.key)
                             .map(u => [u.scales.x.min, u.scales.x.max]); }"""  # the first log's plots
    full = page.evaluate(ranges)
    assert len(full) >= 4 and all(r == full[0] for r in full)
    over = page.query_selector(".u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    mid_x, mid_y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def span(r):
        return r[1] - r[0]

    page.mouse.move(mid_x, mid_y)
    page.mouse.wheel(0, -100)
    page.wait_for_timeout(100)
    wheel = page.evaluate(ranges)
    assert all(r == wheel[0] for r in wheel)  # the log's other plots follow
    assert span(wheel[0]) == pytest.approx(0.8 * span(full[0]), rel=1e-6)
    assert full[0][0] < wheel[0][0] and wheel[0][1] < full[0][1]  # about the cursor, in the middle
    legend = page.eval_on_selector(".u-legend .u-series:nth-child(2) .u-value", "e => e.textContent")
    assert legend not in ("", "-") and np.isfinite(float(legend))  # the value under the cursor
    page.keyboard.down("Shift")
    page.mouse.down()
    page.mouse.move(mid_x + 200, mid_y, steps=5)
    page.mouse.up()
    page.keyboard.up("Shift")
    pan = page.evaluate(ranges)
    assert all(r == pan[0] for r in pan)
    assert span(pan[0]) == pytest.approx(span(wheel[0]), rel=1e-9) and pan[0][0] < wheel[0][0]  # earlier times
    page.mouse.dblclick(mid_x, mid_y)
    page.wait_for_timeout(100)
    assert page.evaluate(ranges) == full
    page.mouse.move(box["x"] + 0.25 * box["width"], mid_y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.5 * box["width"], mid_y, steps=5)
    page.mouse.up()
    page.wait_for_timeout(100)
    select = page.evaluate(ranges)
    assert all(r == select[0] for r in select)
    assert span(select[0]) == pytest.approx(0.25 * span(full[0]), rel=0.05)  # the quarter dragged over
    page.screenshot(path=str(tmp_path / "report.png"), full_page=False)
    passed = write_report(tmp_path / "passed.html", run_batch([batch[0] / "a.parquet"], settings=BatchSettings(jobs=1)))
    page.goto(passed.as_uri())
    page.wait_for_selector("details.log:not([open])")  # a passed log's section, collapsed and not drawn
    assert page.evaluate("window.__plots.length") == 0
    page.click("details.log > summary")
    page.wait_for_function("window.__plots.length > 0")
    assert errors == []
    page.close()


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
