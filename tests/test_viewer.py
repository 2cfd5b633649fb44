"""``view`` and ``--spawn``: a viewer that cannot start is an error; no temporary folder outlives the viewer.

The viewer is ``python -m rerun FILE``; here a fake ``rerun`` package put
first on ``PYTHONPATH`` stands for it, and acts as the real one does without
a display (an error line, exit code 1), exits at once, or stays open for a
while and notes the recording it was given.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EXIT_OUTPUT

FAKES = {
    "no-display": "import sys\nprint('Error: winit EventLoopError: neither WAYLAND_DISPLAY nor DISPLAY is set.',"
                  " file=sys.stderr)\nsys.exit(1)\n",
    "quits": "import sys\nsys.exit(0)\n",
    "stays": "import os, sys, time\nfrom pathlib import Path\n"
             "Path(os.environ['FAKE_VIEWER_SAW']).write_text(f'{sys.argv[1]} {Path(sys.argv[1]).stat().st_size}')\n"
             "time.sleep(3)\n",
}  # fmt: skip


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    from epslog.sim.files import simulate_file

    return simulate_file(tmp_path_factory.mktemp("view") / "short.parquet", seed=3, duration=2.5).output


@pytest.fixture()
def temp_root(tmp_path, monkeypatch):
    """The folder Python's tempfile uses for the duration of the test, to see what is left in it."""
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    return root


def fake_viewer(tmp_path, monkeypatch, kind: str) -> None:
    package = tmp_path / "fake" / "rerun"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "__main__.py").write_text(FAKES[kind])
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "fake"))
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setenv("FAKE_VIEWER_SAW", str(tmp_path / "saw.txt"))


@pytest.mark.parametrize("command", [["view"], ["estimate", "--spawn"], ["validate", "--spawn"]])
def test_a_viewer_without_a_display_is_an_error_and_leaves_no_folder(log, tmp_path, temp_root, monkeypatch,
                                                                     command):  # fmt: skip
    fake_viewer(tmp_path, monkeypatch, "no-display")
    r = CliRunner().invoke(cli, [command[0], str(log), *command[1:]])
    assert r.exit_code == EXIT_OUTPUT, r.output
    error = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert error == [f"Error: cannot open the Rerun viewer on {error[0].split(' on ')[1].split(':')[0]}: the viewer "
                     "ended at once (exit code 1): Error: winit EventLoopError: neither WAYLAND_DISPLAY nor DISPLAY "
                     "is set."]  # fmt: skip
    assert list(temp_root.iterdir()) == []
    if command[0] == "validate":
        assert "rack_force" in r.output  # the metrics are printed before the viewer is tried


def test_a_viewer_that_quits_at_once_is_an_error(log, tmp_path, temp_root, monkeypatch):
    fake_viewer(tmp_path, monkeypatch, "quits")
    r = CliRunner().invoke(cli, ["view", str(log)])
    assert r.exit_code == EXIT_OUTPUT
    assert "the viewer ended at once (exit code 0)" in r.output
    assert list(temp_root.iterdir()) == []


def test_no_display_is_said_before_the_viewer_is_tried(log, tmp_path, temp_root, monkeypatch):
    fake_viewer(tmp_path, monkeypatch, "stays")
    for key in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(key, raising=False)
    r = CliRunner().invoke(cli, ["view", str(log)])
    assert r.exit_code == EXIT_OUTPUT
    assert "no display (DISPLAY and WAYLAND_DISPLAY are not set)" in r.output
    assert not (tmp_path / "saw.txt").exists()  # never started
    assert list(temp_root.iterdir()) == []


def test_a_viewer_that_opens_gets_the_recording_and_its_folder_goes_when_it_closes(log, tmp_path, temp_root,
                                                                                   monkeypatch):  # fmt: skip
    fake_viewer(tmp_path, monkeypatch, "stays")
    r = CliRunner().invoke(cli, ["view", str(log)])
    assert r.exit_code == 0, r.output
    recording, size = (tmp_path / "saw.txt").read_text().split()
    assert Path(recording).parent.parent == temp_root and int(size) > 10_000  # the whole recording was there
    assert list(temp_root.iterdir())  # kept while the viewer is open
    end = time.monotonic() + 15
    while list(temp_root.iterdir()) and time.monotonic() < end:
        time.sleep(0.1)
    assert list(temp_root.iterdir()) == []  # and removed once it is closed


def test_spawn_with_the_users_recording_keeps_it(log, tmp_path, temp_root, monkeypatch):
    fake_viewer(tmp_path, monkeypatch, "no-display")
    rrd = tmp_path / "mine.rrd"
    r = CliRunner().invoke(cli, ["estimate", str(log), "--spawn", "--rrd", str(rrd)])
    assert r.exit_code == EXIT_OUTPUT
    assert rrd.exists()  # written as asked; only the viewer failed
    assert list(temp_root.iterdir()) == []
