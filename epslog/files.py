"""Atomic file output that never overwrites an input, and outputs written together: every one or none."""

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


def check_output_folder(out: str | Path) -> None:
    """Raise :class:`OutputError` unless ``out``'s folder exists and this process may create files in it.

    Cheap, and run before the work: an output that cannot be written is
    found before any log is read, not after.  (The write itself may still
    fail, on a full disk for one; it is atomic then too.)
    """
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.exists():
        raise OutputError(f"{out}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: cannot write in {parent}: permission denied")
    if out.is_dir():
        raise OutputError(f"{out}: is a folder")


def _temp_beside(out: Path) -> Path:
    """An empty temporary file in ``out``'s folder, with the permissions a plain ``open()`` would give.

    Call it with SIGINT and SIGTERM held (:func:`~epslog.runtime.interrupts.held_signals`) and note the file
    within that block, so that an interrupt comes once the caller knows the file (and removes it).
    """
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{out}: the folder {parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write in {parent}: {exc.strerror or exc}") from None
    os.close(fd)
    # mkstemp creates 0600
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(out: str | Path, *, inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``out``; rename it to ``out`` if the block succeeds.

    On any exception the temporary file is removed and ``out`` is untouched,
    so a reader never sees a half-written file.
    """
    from .runtime.interrupts import held_signals

    out = Path(out)
    check_not_input(out, inputs)
    made: list[Path] = []
    try:
        with held_signals():  # an interrupt comes once the temporary file is noted, to be removed
            made.append(_temp_beside(out))
        yield made[0]
        os.replace(made[0], out)
    except OSError as exc:
        for tmp in made:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"{out}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        for tmp in made:
            tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, never over one of ``inputs``."""
    path = Path(path)
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


#: Most places :func:`json_text` lists where it wrote ``null`` for a number that was not finite.
NON_FINITE_LISTED = 20


def json_text(data, *, default=None) -> str:
    """``data`` as indented JSON text ending in a newline: valid JSON whatever numbers it holds.

    A NaN or infinite number (a metric of a run whose values overflowed,
    say) is written as ``null``, and a mapping at the top gains the key
    ``non_finite``: where they were (their key paths, the first
    :data:`NON_FINITE_LISTED`), how many, and why they are ``null``, so
    that a reader of the JSON learns it from the file itself.
    """
    import json

    found: list[str] = []
    clean = _finite_only(data, "", found)
    if found and isinstance(clean, dict):
        clean["non_finite"] = {"count": len(found), "paths": found[:NON_FINITE_LISTED],
                               "reason": "not finite numbers (an overflow, or no samples to compute them from), "
                                         "written as null"}  # fmt: skip
    return json.dumps(clean, indent=2, allow_nan=False, default=default) + "\n"


def _finite_only(value, path: str, found: list[str]):
    """``value`` with every non-finite float replaced by ``None`` (their paths appended to ``found``)."""
    import math

    if isinstance(value, float):
        if math.isfinite(value):
            return value
        found.append(path or "(top)")
        return None
    if isinstance(value, dict):
        return {k: _finite_only(v, f"{path}.{k}" if path else str(k), found) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_only(v, f"{path}[{i}]", found) for i, v in enumerate(value)]
    if type(value).__module__ == "numpy" and hasattr(value, "item"):  # a numpy scalar or array
        return _finite_only(value.tolist() if hasattr(value, "tolist") else value.item(), path, found)
    return value


def write_json(path: str | Path, data, *, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` as :func:`json_text` atomically, never over one of ``inputs``."""
    return write_text(path, json_text(data), inputs=inputs)


@contextlib.contextmanager
def atomic_paths(outs: Iterable[str | Path], *, inputs: Iterable[str | Path] = (),
                 detail: str = "every output written") -> Iterator[list[Path]]:  # fmt: skip
    """Yield a temporary path beside each of ``outs``; rename them all into place if the block succeeds.

    Every output is written or none: on an exception in the block every
    temporary file is removed and no output touched; the renames run with
    SIGINT and SIGTERM held back (:func:`epslog.runtime.interrupts.held_signals`),
    so that a signal arriving then takes effect once all are done (the
    :class:`~epslog.errors.Interrupted` it raises then carries ``detail``).
    Should a rename fail (a folder removed meanwhile), the outputs already
    renamed are removed again.
    """
    from .runtime.interrupts import held_signals

    outs = [Path(o) for o in outs]
    inputs = list(inputs)
    tmps: list[Path] = []
    try:
        with held_signals():  # an interrupt comes once every temporary file made is noted, to be removed
            for out in outs:
                check_not_input(out, inputs)
                tmps.append(_temp_beside(out))
        try:
            yield list(tmps)
        except OSError as exc:  # which output failed: the one whose temporary file the error names, if any
            named = [o for o, t in zip(outs, tmps) if exc.filename is not None and str(t) == str(exc.filename)]
            raise OutputError(f"{', '.join(map(str, named or outs))}: cannot write: {exc.strerror or exc}") from None
        with held_signals(detail=detail):
            done: list[Path] = []
            try:
                for tmp, out in zip(tmps, outs):
                    os.replace(tmp, out)
                    done.append(out)
            except OSError as exc:
                for out in done:
                    out.unlink(missing_ok=True)
                raise OutputError(f"{outs[len(done)]}: cannot write: {exc.strerror or exc}") from None
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
