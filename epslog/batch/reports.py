"""Batch reports: JSON, Markdown, JUnit XML and self-contained HTML, chosen by suffix.

``.json``
    Everything: options, every log's metrics, gates, errors, the baseline
    comparison (:meth:`epslog.batch.run.BatchResult.to_dict`).
``.md``
    A summary table to paste into a merge request, then the failed gates,
    the errors and the regressions.
``.xml``
    JUnit XML: one test case per log (an ``<error>`` when it could not be
    processed), one per log and gate (a ``<failure>`` when the gate failed),
    and one per log for the baseline comparison; GitLab, Jenkins and GitHub
    show them as tests.
``.html``
    One page, no network: the summary table, and per log its metrics and
    interactive plots of each estimate against its reference and of its
    error (:mod:`epslog.batch.page`).

Every report is written atomically and never over an input; the reports of
one batch are written together, every one or none (:func:`write_reports`).
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path

from ..errors import OptionError, OutputError
from ..files import atomic_paths, json_text
from ..quantities import QUANTITIES, UNITS

REPORT_SUFFIXES = (".json", ".md", ".xml", ".html")

#: Short labels of the quantities in the tables.
LABELS = {q.name: q.label for q in QUANTITIES.values()}
_SUMMARY_QUANTITIES = ("driver_torque", "shaft_velocity", "rack_force")
_STATUS = {"passed": "pass", "failed": "FAIL", "error": "ERROR"}


def write_report(path: str | Path, batch, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``batch`` (a :class:`~epslog.batch.run.BatchResult`) in the format of ``path``'s suffix.

    Parameters
    ----------
    path : str or Path
        ``.json``, ``.md``, ``.xml`` (JUnit) or ``.html``.
    batch : BatchResult
        The batch.
    inputs : iterable of paths
        Files the report must not overwrite (the logs, the baseline, the
        parameter file, the map and its DBC files are added to them).

    Raises
    ------
    OptionError
        An unknown suffix (a usage error, exit code 2).
    OutputError
        The file cannot be written.
    """
    return write_reports([path], batch, inputs=inputs)[0]


def write_reports(paths: Sequence[str | Path], batch, *, inputs: Iterable[str | Path] = ()) -> list[Path]:
    """Write ``batch`` to every one of ``paths`` (each in the format of its suffix), every one or none.

    Each is rendered and written to a temporary file first; they are renamed
    into place together once all are (:func:`epslog.files.atomic_paths`), so
    that an error or an interrupt on the way leaves none of them written.
    Raises as :func:`write_report` does.
    """
    paths = [Path(p) for p in paths]
    for path in paths:
        if path.suffix.lower() not in REPORT_SUFFIXES:
            raise OptionError(f"{path}: unknown report format '{path.suffix}' (use {', '.join(REPORT_SUFFIXES)})")
    from ..io.inputs import command_inputs

    read = batch.settings.read  # the map, its DBC files and the parameter file too
    protected = [*inputs, *(o.path for o in batch.outcomes),
                 *(p for _, p in command_inputs(params=batch.params_source, read=read))]  # fmt: skip
    if batch.baseline is not None:
        protected.append(batch.baseline.baseline)
    with atomic_paths(paths, inputs=protected, detail="every report written") as tmps:
        for path, tmp in zip(paths, tmps):
            text = render_report(batch, path.suffix)
            try:
                tmp.write_text(text, encoding="utf-8")
            except OSError as exc:
                raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return paths


def render_report(batch, suffix: str) -> str:
    """The text of ``batch``'s report in the format of ``suffix`` (one of :data:`REPORT_SUFFIXES`)."""
    renderers = {".json": render_json, ".md": render_markdown, ".xml": render_junit, ".html": render_html}
    try:
        return renderers[suffix.lower()](batch)
    except KeyError:
        raise OptionError(f"unknown report format '{suffix}' (use {', '.join(REPORT_SUFFIXES)})") from None


# ---------------------------------------------------------------------------
# JSON


def render_json(batch) -> str:
    """The JSON report (strict JSON: undefined metrics are ``null``)."""
    return json_text(batch.to_dict())


# ---------------------------------------------------------------------------
# Markdown


#: The characters of a name or message that Markdown would read as markup (emphasis, links, images, raw
#: HTML, entities, code, table cells), each written with a backslash: CommonMark takes any ASCII punctuation
#: escaped so as itself.  An underscore between two letters or digits cannot emphasise (``rack_force``) and
#: is left as it is; parentheses make a link only after a bracket, which is escaped.
_MD_SPECIAL = re.compile(r"([\\`*{}\[\]<>#!|~&]|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9]))")


def _one_line(text) -> str:
    return " ".join(str(text).splitlines())


def _md(text) -> str:
    """``text`` (a log's name, a message) as Markdown text that renders as the characters it holds, on one line."""
    out = _MD_SPECIAL.sub(r"\\\1", _one_line(text))
    # a list or heading marker at the start of a line (``- ``, ``+ ``, ``=``, ``1.``)
    out = re.sub(r"^(\d+)([.)])", r"\1\\\2", out)
    return "\\" + out if out[:1] in ("-", "+", "=") else out


def _code(text, *, cell: bool = False) -> str:
    """``text`` as a Markdown code span, whatever backticks it holds: its fence one longer than their longest run.

    In a table ``cell`` its pipes are escaped (GitHub's tables split cells
    on them before the code span is read, and take ``\\|`` as a pipe there).
    """
    body = _one_line(text)
    fence = "`" * (max((len(run) for run in re.findall(r"`+", body)), default=0) + 1)
    if body[:1] == "`" or body[-1:] == "`" or (body[:1] == " " and body[-1:] == " " and body.strip()):
        body = f" {body} "  # CommonMark strips one space from each end of such a span
    if cell:
        body = body.replace("|", "\\|")
    return f"{fence}{body}{fence}"


def _g(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.4g}"


def _summary_cell(outcome, q: str) -> str:
    r = outcome.result
    if r is None:
        return "-"
    m = r.quantities.get(q)
    if m is None:
        return "no reference"
    pct = m.value("nrmse_peak")
    return f"{m.rmse:.4g}" + (f" ({100 * pct:.2f} %)" if pct is not None else "")


def _references_used(batch) -> dict[str, str]:
    """By summary quantity, the references its metrics were computed against over the batch's logs.

    ``{"rack_force": "rack_force_true channel (ground truth) (2 logs), rack_force sensor (1 log)"}``; the
    log count is left out where every processed log used the same.
    """
    out = {}
    results = [o.result for o in batch.outcomes if o.result is not None]
    for q in _SUMMARY_QUANTITIES:
        counts: dict[str, int] = {}
        for r in results:
            source = r.references.get(q) or f"none ({r.missing.get(q, 'no reference')})"
            counts[source] = counts.get(source, 0) + 1
        if len(counts) == 1:
            out[q] = next(iter(counts))
        elif counts:
            out[q] = ", ".join(f"{src} ({n} log{'s' if n > 1 else ''})" for src, n in counts.items())
    return out


def render_markdown(batch) -> str:
    """A Markdown summary: the table, then failed gates, errors and regressions."""
    c = batch.counts()
    lines = [
        "## epslog validation",
        "",
        f"{len(batch.outcomes)} logs: **{c['passed']} passed**, **{c['failed']} failed a gate**, "
        f"**{c['error']} errors**; method `{batch.method}`, first {batch.skip:g} s skipped, "
        f"exit code {batch.exit_code}.",
    ]
    if batch.gates:
        lines.append("Gates (`--fail-if`): " + ", ".join(_code(g.text) for g in batch.gates) + ".")
    lines += ["", "| log | result | " + " | ".join(
        f"{LABELS[q]} RMSE [{UNITS[q]}] (% of peak)" for q in _SUMMARY_QUANTITIES) + " | gates |"]  # fmt: skip
    lines.append("|" + "---|" * (3 + len(_SUMMARY_QUANTITIES)))
    for o in batch.outcomes:
        gates = f"{len(o.gates) - len(o.failed_gates)}/{len(o.gates)} ok" if o.gates else "-"
        cells = [_code(o.path, cell=True), _STATUS[o.status], *(_summary_cell(o, q) for q in _SUMMARY_QUANTITIES), gates]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "RMSE after the skipped start; % of peak = RMSE / max |reference|. References used: "
              + "; ".join(f"{LABELS[q]}: {_md(used)}" for q, used in _references_used(batch).items()) + "."]  # fmt: skip
    failed = [(o, g) for o in batch.outcomes for g in o.failed_gates]
    if failed:
        lines += ["", "### Failed gates", ""]
        lines += [f"- {_code(o.path)}: {_md(g.message)}" for o, g in failed]
    errors = [o for o in batch.outcomes if o.status == "error"]
    if errors:
        lines += ["", "### Errors", ""]
        lines += [f"- {_code(o.path)} (exit code {o.exit_code}): {_md(o.error)}" for o in errors]
    warned = [w for o in batch.outcomes for w in o.warnings]
    if warned:
        lines += ["", "### Warnings", ""]
        lines += [f"- {_md(w)}" for w in warned]
    sensors = [(o, line) for o in batch.outcomes if o.result for line in o.result.sensor_lines()]
    if sensors:
        lines += ["", "### Sensors (offsets and delays)", ""]
        lines += [f"- {_code(o.path)}: {_md(line)}" for o, line in sensors]
    missing = [(o, q, why) for o in batch.outcomes if o.result for q, why in o.result.missing.items()]
    if missing:
        lines += ["", "### Missing references", ""]
        lines += [f"- {_code(o.path)}: {q}: {_md(why)}" for o, q, why in missing]
    if batch.baseline is not None:
        b = batch.baseline
        lines += ["", f"### Baseline {_code(b.baseline)}", "",
                  f"{b.compared} values compared, tolerance {100 * b.tolerance:g} %: "
                  f"**{len(b.regressions)} regressions**."]  # fmt: skip
        if b.regressions:
            lines += ["", "| log | quantity | what got worse |", "|---|---|---|"]
            lines += [f"| {_code(log, cell=True)} | {_md(q)} | {_md(_regression_text(regs))} |" for log, q, regs in b.grouped()]
        if b.notes:
            lines += [""] + [f"- {_md(n)}" for n in b.notes]
    return "\n".join(lines) + "\n"


def _regression_text(regs) -> str:
    """What got worse in one log and quantity: its metrics' changes, or the message of a status change."""
    return "; ".join(r.change or r.message for r in regs)


# ---------------------------------------------------------------------------
# JUnit XML

#: What XML 1.0 cannot hold: the complement of its ``Char`` production, spelled out (compiling the
#: complement as a negated class was slow, and ran on every start of the command line).
_XML_BAD = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def _x(text) -> str:
    """Text with the characters XML 1.0 cannot hold removed."""
    return _XML_BAD.sub("", str(text))


def render_junit(batch) -> str:
    """JUnit XML: a test case per log, per log and gate, and per log for the baseline."""
    import xml.etree.ElementTree as ET

    cases = []
    regressions: dict[str, list] = {}
    if batch.baseline is not None:
        for r in batch.baseline.regressions:
            regressions.setdefault(r.log, []).append(r)
    for o in batch.outcomes:
        secs = f"{o.seconds:.3f}"
        case = ET.Element("testcase", {"classname": _x(o.path), "name": "validate", "file": _x(o.path), "time": secs})
        if o.status == "error":
            ET.SubElement(case, "error", {"message": _x(o.error), "type": f"exit code {o.exit_code}"}).text = _x(o.error)
        elif o.result is not None:
            out = ET.SubElement(case, "system-out")
            out.text = _x(o.result.format_table())
        cases.append(case)
        for g in batch.gates:
            gcase = ET.Element("testcase", {"classname": _x(o.path), "name": _x(f"fail-if {g.text}"),
                                            "file": _x(o.path), "time": "0"})  # fmt: skip
            res = next((r for r in o.gates if r.gate == g), None)
            if res is None:
                ET.SubElement(gcase, "skipped", {"message": "the log could not be processed"})
            elif res.failed:
                ET.SubElement(gcase, "failure", {"message": _x(res.message), "type": "gate"}).text = _x(res.message)
            cases.append(gcase)
        if batch.baseline is not None:
            bcase = ET.Element("testcase", {"classname": _x(o.path), "name": "baseline", "file": _x(o.path),
                                            "time": "0"})  # fmt: skip
            regs = regressions.get(o.path, [])
            if regs:
                msg = f"{len(regs)} metric{'s' if len(regs) > 1 else ''} got worse than in {batch.baseline.baseline}"
                ET.SubElement(bcase, "failure", {"message": _x(msg), "type": "regression"}).text = _x(
                    "\n".join(batch.baseline.lines(o.path, detail=True)))
            elif o.result is None:
                ET.SubElement(bcase, "skipped", {"message": "the log could not be processed"})
            cases.append(bcase)
    failures = sum(1 for c in cases if c.find("failure") is not None)
    errors = sum(1 for c in cases if c.find("error") is not None)
    skipped = sum(1 for c in cases if c.find("skipped") is not None)
    attrs = {"name": "epslog validate", "tests": str(len(cases)), "failures": str(failures), "errors": str(errors),
             "skipped": str(skipped), "time": f"{batch.seconds:.3f}",
             "timestamp": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S")}  # fmt: skip
    root = ET.Element("testsuites", {k: v for k, v in attrs.items() if k not in ("timestamp", "skipped")})
    suite = ET.SubElement(root, "testsuite", attrs)
    props = ET.SubElement(suite, "properties")
    for name, value in (("method", batch.method), ("skip", f"{batch.skip:g}"), ("params", batch.params_source)):
        ET.SubElement(props, "property", {"name": name, "value": _x(value)})
    suite.extend(cases)
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ---------------------------------------------------------------------------
# HTML: interactive plots on one self-contained page (epslog/batch/page.py)


def render_html(batch) -> str:
    """A self-contained HTML page (:mod:`epslog.batch.page`): inline CSS, plotting library and data, nothing
    fetched."""
    from ..metrics import METRICS
    from .page import head, legend_note, quantity_plots, regions_of, signal_plots, tail

    e = html.escape
    c = batch.counts()
    parts = [head("epslog validation report"),
             "<h1>epslog validation report</h1>",
             f"<p>{len(batch.outcomes)} logs: {c['passed']} passed, {c['failed']} failed a gate, {c['error']} errors; "
             f"method <code>{e(batch.method)}</code>, first {batch.skip:g} s skipped, parameters {e(batch.params_source)}; "
             f"exit code {batch.exit_code}.</p>"]  # fmt: skip
    if batch.gates:
        parts.append("<p>Gates: " + ", ".join(f"<code>{e(g.text)}</code>" for g in batch.gates) + "</p>")
    parts.append("<table><tr><th>log</th><th>result</th>" + "".join(
        f"<th>{e(LABELS[q])} RMSE [{e(UNITS[q])}] (% of peak)</th>" for q in _SUMMARY_QUANTITIES)
        + "<th>gates</th></tr>")  # fmt: skip
    for i, o in enumerate(batch.outcomes):
        gates = f"{len(o.gates) - len(o.failed_gates)}/{len(o.gates)} ok" if o.gates else "-"
        parts.append(f'<tr><td><a href="#log{i}">{e(o.path)}</a></td><td class="{o.status}">{_STATUS[o.status]}</td>'
                     + "".join(f"<td>{e(_summary_cell(o, q))}</td>" for q in _SUMMARY_QUANTITIES)
                     + f"<td>{gates}</td></tr>")  # fmt: skip
    parts.append("</table><p>% of peak = RMSE / max |reference|; nrmse = RMSE / peak-to-peak range of the "
                 "reference; lag_s &gt; 0: the estimate lags behind the reference.</p>")  # fmt: skip
    parts.append(legend_note())
    if batch.baseline is not None:
        b = batch.baseline
        parts.append(f"<h2>Baseline {e(b.baseline)}</h2><p>{b.compared} values compared, tolerance "
                     f"{100 * b.tolerance:g} %: {len(b.regressions)} regressions.</p>")  # fmt: skip
        if b.regressions:
            parts.append("<table><tr><th>log</th><th>quantity</th><th>what got worse</th></tr>")
            parts += [f"<tr><td>{e(log)}</td><td>{e(q)}</td><td>{e(_regression_text(regs))}</td></tr>"
                      for log, q, regs in b.grouped()]  # fmt: skip
            parts.append("</table>")
        if b.notes:
            parts.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in b.notes) + "</ul>")
    for i, o in enumerate(batch.outcomes):
        opened = "" if o.status == "passed" else " open"  # a log that passed is one line until opened
        parts.append(f'<details class="log" id="log{i}"{opened}><summary>{e(o.path)} '
                     f'<span class="{o.status}">{_STATUS[o.status]}</span></summary>')  # fmt: skip
        if o.error:
            parts.append(f'<p class="error">Error (exit code {o.exit_code}): {e(o.error)}</p>')
        for w in o.warnings:
            parts.append(f"<p>Warning: {e(w)}</p>")
        for g in o.gates:
            parts.append(f'<p class="{"failed" if g.failed else "passed"}">{e(g.message)}</p>')
        r = o.result
        if r is not None:
            qs = list(r.quantities)
            parts.append(f"<p>Window {r.window[0]:.3f} to {r.window[1]:.3f} s, {r.window_samples} of the log's {r.samples} samples.</p>")
            parts.append("<table><tr><th>metric</th>" + "".join(f"<th>{e(q)} [{e(UNITS[q])}]</th>" for q in qs)
                         + "</tr>")  # fmt: skip
            for metric in (*METRICS, "band", "peak"):
                parts.append(f'<tr><td title="{e(METRICS.get(metric, ""))}">{e(metric)}</td>'
                             + "".join(f"<td>{_g(r.quantities[q].value(metric))}</td>" for q in qs) + "</tr>")  # fmt: skip
            parts.append("</table><ul>" + "".join(f"<li>{e(q)}: {e(s)}</li>" for q, s in r.references.items())
                         + "".join(f"<li>{e(q)}: missing, {e(w)}</li>" for q, w in r.missing.items()) + "</ul>")  # fmt: skip
            if r.reconstruction is not None:
                rc = r.reconstruction
                parts.append(f"<p>T_d_ref of eq. (1a) against the driver_torque channel: RMSE {rc.metrics.rmse:.4g} "
                             f"Nm, max |error| {100 * rc.max_abs_over_peak:.2f} % of the peak.</p>")  # fmt: skip
            regions = regions_of(r, o.path)
            parts += [quantity_plots(q, tr, r, group=f"log{i}", regions=regions) for q, tr in r.traces.items()]
            parts.append(signal_plots(r, group=f"log{i}", regions=regions))
        parts.append("</details>")
    parts.append(tail())
    return "\n".join(parts) + "\n"
