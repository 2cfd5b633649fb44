"""Makes the screenshots in docs/: the HTML batch report in headless Chromium and the Rerun viewer.

Run from the repository root, on a machine with playwright and a Chromium (its own download or the
system's, e.g. Debian's ``chromium``), ``xvfb-run`` (Debian's ``xvfb``) and a Vulkan driver (Debian's
``mesa-vulkan-drivers``, a software renderer will do)::

    python docs/screenshots.py

Both pictures come from the sample logs through the commands a user runs: ``epslog batch ... --report
report.html`` and ``epslog validate ... --rrd``.  The tests check the same things where the tools are
installed (tests/test_reports.py, tests/test_rrd.py); this script only keeps the pictures in docs/ true.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]  # fmt: skip


def epslog(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "epslog", *args], cwd=ROOT, check=False, capture_output=True)


def report(tmp: Path) -> Path:
    """The report of the three sample logs with a gate the lane change fails (so its section is open), in a
    1400 x 1000 window, zoomed in twice with the wheel about the middle of its error plot and the cursor on it."""
    from playwright.sync_api import sync_playwright

    page_file = tmp / "report.html"
    epslog("batch", "sample_logs/*.parquet", "--fail-if", "rack_force.nrmse_peak > 0.02", "--report", str(page_file))
    out = DOCS / "report.png"
    with sync_playwright() as pw:
        browser = None
        for path in (None, shutil.which("chromium"), shutil.which("chromium-browser"), shutil.which("google-chrome")):
            try:
                browser = pw.chromium.launch(executable_path=path, args=BROWSER_ARGS)
                break
            except Exception:  # noqa: BLE001 - not this browser; the next
                continue
        if browser is None:
            raise SystemExit("no headless Chromium: install playwright's (playwright install chromium) or the system's")
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(page_file.as_uri())
        page.wait_for_selector(".uplot")
        page.evaluate("document.querySelector('details.log[open] .plot').scrollIntoView()")
        box = page.query_selector_all("details.log[open] .u-over")[1].bounding_box()
        page.mouse.move(box["x"] + 0.62 * box["width"], box["y"] + box["height"] / 2)
        for _ in range(2):
            page.mouse.wheel(0, -300)
            page.wait_for_timeout(100)
        page.mouse.move(box["x"] + 0.55 * box["width"], box["y"] + box["height"] / 2)
        page.wait_for_timeout(200)
        page.screenshot(path=str(out))
        browser.close()
    return out


def viewer(tmp: Path) -> Path:
    """The Rerun viewer on ``validate sample_logs/paper.parquet --rrd``, 1440 x 900 at twice the pixels, kept
    at 1440 x 900."""
    from PIL import Image

    rrd = tmp / "paper.rrd"
    epslog("validate", "sample_logs/paper.parquet", "--rrd", str(rrd))
    shot = tmp / "viewer.png"
    env = {**os.environ, "HOME": str(tmp), "XDG_RUNTIME_DIR": str(tmp)}
    subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", sys.executable, "-m", "rerun", "--renderer",
                    "vulkan", "--window-size", "1440x900", "--screenshot-to", str(shot), str(rrd)],
                   env=env, check=True, capture_output=True, timeout=300)  # fmt: skip
    out = DOCS / "rerun_layout.png"
    Image.open(shot).convert("RGB").resize((1440, 900), Image.LANCZOS).save(out, optimize=True)
    return out


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        for make in (report, viewer):
            print("wrote", make(Path(tmp)).relative_to(ROOT))
