"""Atomic file output that never overwrites an input."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import OutputError


def check_not_input(out: Path, inputs: Iterable[str | Path]) -> None:
    """Raise :class:`OutputError` if ``out`` is (a link to) one of ``inputs``."""
    target = Path(out).resolve()
    for path in inputs:
        path = Path(path)
        if path.exists() and (path.resolve() == target or (target.exists() and os.path.samefile(path, target))):
            raise OutputError(f"{out}: refusing to overwrite the input file {path}")


@contextlib.contextmanager
def atomic_path(out: str | Path, *, inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``out``; rename it to ``out`` if the block succeeds.

    On any exception the temporary file is removed and ``out`` is untouched,
    so a reader never sees a half-written file.
    """
    out = Path(out)
    check_not_input(out, inputs)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{out}: the folder {parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write in {parent}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the output the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, out)
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        raise OutputError(f"{out}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, never over one of ``inputs``."""
    path = Path(path)
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def json_text(data) -> str:
    """``data`` as indented JSON text ending in a newline (no NaN: they are ``null`` upstream)."""
    import json

    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_json(path: str | Path, data, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` as :func:`json_text` atomically, never over one of ``inputs``."""
    return write_text(path, json_text(data), inputs=inputs)
