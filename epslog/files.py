"""Files in and out: inputs read as what they claim to be, outputs written atomically and never over an input.

Reading: :func:`read_bounded` reads a file that names things (a mapping
file, a parameter file, a sensors file, a DBC file, a baseline report) only
if it is a regular file of at most its kind's size (:data:`SIZE_LIMITS`), so
that ``--map /dev/zero``, a FIFO, a folder or a file of ``/proc`` is one
error line, and never a read without end; :func:`excerpt` and
:func:`toml_error` are what an error may show of a file's text (a line
number and a few printable characters, never more).

Writing: :func:`check_outputs` refuses, before any work, an output into a
missing or read-only folder and an output that is one of the command's
inputs (by real path and by inode: a symbolic or hard link to an input is
the input); :func:`atomic_path` and :func:`atomic_paths` write through a
temporary file beside the output, every output or none.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import EpslogError, OutputError

_MiB = 1 << 20

#: The largest file of each kind that names things [bytes]: a mapping file, a
#: parameter file and a sensors file are a few kB (4 MiB leaves room for
#: comments); the DBC of a whole vehicle a few MB (16 MiB: cantools' load
#: takes minutes and a few GB of memory beyond that); a baseline is a batch's
#: JSON report (256 MiB: tens of thousands of logs).
SIZE_LIMITS = {"mapping file": 4 * _MiB, "parameter file": 4 * _MiB, "sensors file": 4 * _MiB,
               "DBC file": 16 * _MiB, "baseline": 256 * _MiB}  # fmt: skip

#: The longest excerpt of a file's text an error message shows [characters].
EXCERPT_CHARS = 40


def _pseudo_devices() -> frozenset[int]:
    """The devices of the kernel's pseudo file systems (``/proc``, ``/sys``, ``/dev``), whose files are no inputs.

    Only those mounted on their own: in a chroot where ``/dev`` is a plain
    folder of the root file system, that device holds every other file too.
    """
    devices = set()
    with contextlib.suppress(OSError):
        root = os.stat("/").st_dev
        for folder in ("/proc", "/sys", "/dev"):
            with contextlib.suppress(OSError):
                devices.add(os.stat(folder).st_dev)
        devices.discard(root)
    return frozenset(devices)


def _size(n: int) -> str:
    return f"{n / _MiB:.3g} MiB" if n >= _MiB else f"{n} bytes"


def read_bounded(path: str | Path, *, kind: str, error: type[EpslogError] = EpslogError,
                 limit: int | None = None, label: str | None = None) -> bytes:  # fmt: skip
    """The bytes of the regular file ``path``, refused unless it is one of at most ``limit`` bytes.

    Parameters
    ----------
    path : str or Path
        The file (a symbolic link is followed).
    kind : str
        What the file is to be, for messages (``"mapping file"``); its limit is
        ``SIZE_LIMITS[kind]`` unless ``limit`` is given.
    error : type
        The :class:`~epslog.errors.EpslogError` subclass raised.
    limit : int, optional
        The largest size accepted [bytes].
    label : str, optional
        How messages name the file (default: ``path``).

    Raises
    ------
    EpslogError
        (``error``) Missing or unreadable; a folder, a device, a FIFO, a
        socket or a file of ``/proc``, ``/sys`` or ``/dev`` (no regular
        file, or one whose size is not what it reads); larger than the
        limit.  The message names the file and why, never its contents.
    """
    label = str(path) if label is None else label
    limit = SIZE_LIMITS[kind] if limit is None else limit
    try:  # O_NONBLOCK: opening a FIFO does not wait for a writer
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{label}: no such {kind if kind.endswith('file') else 'file'}") from None
    except IsADirectoryError:
        raise error(f"{label}: is a folder, not a {kind}") from None
    except OSError as exc:
        raise error(f"{label}: cannot read the {kind}: {exc.strerror or type(exc).__name__}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"{label}: is a folder, not a {kind}")
        if not stat.S_ISREG(st.st_mode) or st.st_dev in _pseudo_devices():
            raise error(f"{label}: is not a regular file (a device, a FIFO, a socket or a system file), "
                        f"not a {kind}")  # fmt: skip
        if st.st_size > limit:
            raise error(f"{label}: is {_size(st.st_size)}, more than a {kind} may be ({_size(limit)})")
        chunks, got = [], 0
        while got <= limit:
            chunk = os.read(fd, min(limit + 1 - got, _MiB))
            if not chunk:
                break
            chunks.append(chunk)
            got += len(chunk)
    except OSError as exc:
        raise error(f"{label}: cannot read the {kind}: {exc.strerror or type(exc).__name__}") from None
    finally:
        os.close(fd)
    if got != st.st_size:  # a system file that says 0 bytes and reads more, or one being written
        raise error(f"{label}: its size changed while it was read ({_size(st.st_size)} stated, "
                    f"{'more' if got > st.st_size else _size(got)} read): not a {kind} to read")  # fmt: skip
    return b"".join(chunks)


def read_bounded_text(path: str | Path, *, kind: str, error: type[EpslogError] = EpslogError,
                      encoding: str = "utf-8", label: str | None = None) -> str:  # fmt: skip
    """:func:`read_bounded` decoded; a byte that is not ``encoding`` is an error naming its line, not the text."""
    data = read_bounded(path, kind=kind, error=error, label=label)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise error(f"{str(path) if label is None else label}: not a text file, not a {kind} "
                    f"(byte {exc.start}, on line {line}, is not {encoding.upper()})") from None  # fmt: skip


def excerpt(value, *, width: int = EXCERPT_CHARS) -> str:
    """``value`` as an error may show it: at most ``width`` characters, every unprintable one as ``?``.

    A string is quoted (``'abc'``), anything else is its ``repr`` (``True``,
    ``[1, 2]``); either is cut at ``width`` with an ellipsis.
    """
    text = _printable(value.strip() if isinstance(value, str) else repr(value), width)
    return repr(text) if isinstance(value, str) else text


def _printable(text: str, width: int) -> str:
    """``text`` with every unprintable character as ``?``, cut at ``width`` characters with an ellipsis."""
    text = "".join(c if c.isprintable() else "?" for c in text[: 4 * width])
    return text if len(text) <= width else text[: width - 1] + "\u2026"


_TOML_AT = re.compile(r"^(.*?)\s*\(at line (\d+), column (\d+)\)\s*$", re.S)
_TOML_AT_END = re.compile(r"^(.*?)\s*\(at end of document\)\s*$", re.S)


def toml_error(exc: Exception) -> str:
    """Where and why a TOML text does not parse, without its text: ``line 3, column 9: Invalid value``.

    tomllib's reasons are short, but some quote a key or a character of the
    file: the reason is cut to :data:`EXCERPT_CHARS` printable characters.
    """
    message = str(exc)
    m = _TOML_AT.match(message)
    if m is not None:
        where, reason = f"line {m.group(2)}, column {m.group(3)}", m.group(1)
    else:
        m = _TOML_AT_END.match(message)
        where, reason = ("the end of the file", m.group(1)) if m is not None else ("", message)
    reason = _printable(reason.strip(), EXCERPT_CHARS)
    return f"{where}: {reason}" if where else reason


def one_and_the_same(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` are one file: the same real path, or (both existing) the same device and inode."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(out: Path, inputs: Iterable[str | Path]) -> None:
    """Raise :class:`OutputError` if ``out`` is (a link to) one of ``inputs``."""
    for path in inputs:
        if Path(path).exists() and one_and_the_same(out, path):
            raise OutputError(f"{out}: refusing to overwrite the input file {path}")


def check_outputs(outputs: Iterable[str | Path | None], inputs: Iterable[tuple[str, str | Path | None]]) -> None:
    """Refuse, before any work, an output that cannot be written or that is one of a command's inputs.

    Parameters
    ----------
    outputs : iterable of path or None
        The files the command writes; ``None`` (not asked for) and ``-``
        (standard output) pass.
    inputs : iterable of (str, path or None)
        Every file the command reads, each with what it is for messages
        (``("mapping file", "m.toml")``); ``None`` passes.

    Raises
    ------
    OutputError
        (exit code 4) An output's folder is missing or read-only, an output
        is a folder (:func:`check_output_folder`), an output is one of the
        inputs (:func:`one_and_the_same`: a symbolic or hard link to an input is
        the input), or two outputs are one file.  One line naming the output
        and the input it is.
    """
    named = [(what, Path(p)) for what, p in inputs if p is not None and str(p) != "-"]
    seen: list[Path] = []
    for out in outputs:
        if out is None or str(out) == "-":
            continue
        out = Path(out)
        for what, path in named:
            if one_and_the_same(out, path):
                raise OutputError(f"{out}: refusing to overwrite the input file {path} (the {what})")
        for other in seen:
            if one_and_the_same(out, other):
                raise OutputError(f"{out}: named as two outputs ({other} too)")
        check_output_folder(out)
        seen.append(out)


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
def atomic_path(out: str | Path, *, inputs: Iterable[str | Path] = (), into: str | Path | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``out``; rename it to ``out`` if the block succeeds.

    On any exception the temporary file is removed and ``out`` is untouched,
    so a reader never sees a half-written file.  ``into``: a temporary file
    that the caller renames to ``out`` together with its other outputs
    (:func:`atomic_paths`), yielded as it is, its errors left to the caller.
    """
    from .runtime.interrupts import held_signals

    if into is not None:
        yield Path(into)
        return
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


def write_text(path: str | Path, text: str, *, inputs: Iterable[str | Path] = (), into: str | Path | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, never over one of ``inputs`` (``into``: see :func:`atomic_path`)."""
    path = Path(path)
    with atomic_path(path, inputs=inputs, into=into) as tmp:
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


def write_json(path: str | Path, data, *, inputs: Iterable[str | Path] = (), into: str | Path | None = None) -> Path:
    """Write ``data`` as :func:`json_text` atomically, never over one of ``inputs`` (``into``: see :func:`atomic_path`)."""
    return write_text(path, json_text(data), inputs=inputs, into=into)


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
