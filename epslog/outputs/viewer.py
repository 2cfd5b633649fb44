"""Opening a Rerun recording in the desktop viewer (``epslog view``, ``--spawn``), and saying so when it cannot.

The viewer runs detached from epslog, under a small keeper process
(:data:`KEEPER`) that waits for it and then removes the temporary folder of
a recording written only for it: the command returns while the viewer stays
open, and no temporary folder outlives the viewer.  A viewer that ends
within :data:`GRACE_S` seconds (no display, the ``rerun`` viewer missing,
a crash at start) is a failure: :func:`open_viewer` raises with the
viewer's own error line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from ..errors import OutputError

#: Seconds the viewer must keep running for its start to count as a success [s].  A viewer without a display
#: ends in about a second.
GRACE_S = 2.0

#: The keeper: runs ``python -m rerun RECORDING`` with its output into a log file, then removes the folders
#: given after the log file, and ends with the viewer's exit code, printing the log's last lines on its
#: stderr (which epslog reads when the viewer ended during the grace period).
KEEPER = """
import shutil, subprocess, sys
recording, log, folders = sys.argv[1], sys.argv[2], sys.argv[3:]
try:
    with open(log, "wb") as out:
        code = subprocess.call([sys.executable, "-m", "rerun", recording], stdin=subprocess.DEVNULL, stdout=out,
                               stderr=subprocess.STDOUT)
    with open(log, "rb") as out:
        tail = out.read()[-4000:]
except OSError as exc:
    code, tail = 127, str(exc).encode()
for folder in folders:
    shutil.rmtree(folder, ignore_errors=True)
try:
    sys.stderr.buffer.write(tail)
    sys.stderr.flush()
except OSError:
    pass
sys.exit(code)
"""


def has_display() -> bool:
    """Whether a desktop window can open: always outside Linux and the BSDs, else with an X or Wayland display."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return True
    return any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def open_viewer(path: str | Path, *, remove: str | Path | None = None, grace: float = GRACE_S) -> None:
    """Open the recording ``path`` in the Rerun viewer, detached; raise if the viewer does not start.

    Parameters
    ----------
    path : str or Path
        The ``.rrd`` recording.
    remove : str or Path, optional
        A temporary folder (holding ``path``) to remove once the viewer is
        closed, or at once if it does not start.
    grace : float
        Seconds the viewer must keep running to count as started [s].

    Raises
    ------
    OutputError
        No display, or the viewer ended within ``grace`` seconds (its error
        line is in the message).
    """
    import tempfile

    folders = [str(remove)] if remove is not None else []
    where = f"cannot open the Rerun viewer on {path}"
    if not has_display():
        _remove(folders)
        elsewhere = ("to keep the recording, run estimate or validate with --rrd FILE and open it where there is "
                     "one" if remove is not None
                     else f"open it where there is one: rerun {path}")  # fmt: skip
        raise OutputError(f"{where}: no display (DISPLAY and WAYLAND_DISPLAY are not set); {elsewhere}")
    logs = tempfile.mkdtemp(prefix="epslog-viewer-")
    try:
        keeper = subprocess.Popen([sys.executable, "-c", KEEPER, str(path), os.path.join(logs, "viewer.log"), logs,
                                   *folders], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
    except OSError as exc:
        _remove([logs, *folders])
        raise OutputError(f"{where}: {exc.strerror or exc}") from None
    try:
        code = keeper.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        keeper.stderr.close()  # the keeper writes there only once the viewer ends; a closed pipe it ignores
        # reaped when it ends, should this process outlive it (a library caller; the command line ends first)
        threading.Thread(target=keeper.wait, daemon=True).start()
        return
    tail = keeper.stderr.read().decode("utf-8", "replace")
    keeper.stderr.close()
    _remove([logs, *folders])
    raise OutputError(f"{where}: the viewer ended at once (exit code {code}){_last_error(tail)}")


def _last_error(text: str) -> str:
    """``: <the viewer's last error line>`` from its output (colour codes removed), or empty."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    errors = [ln for ln in lines if re.search(r"\berror\b", ln, re.IGNORECASE)]
    pick = (errors or lines)[-1:] if lines else []
    return f": {pick[0]}" if pick else ""


def _remove(folders) -> None:
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
