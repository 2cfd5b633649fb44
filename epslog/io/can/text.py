"""CAN text traces (Vector ASC, candump ``-l`` logs, PEAK TRC) parsed with numpy.

A text trace is read in chunks of whole lines (:data:`CHUNK` bytes), so an
hour of frames needs the memory of its frames as arrays plus a few chunks,
not a Python object per frame.  Each chunk is split into whitespace
separated tokens at once (:class:`Lines`: byte ranges of every token, the
first token and the token count of every line); the format modules
(:mod:`.asc`, :mod:`.candump`, :mod:`.trc`) pick their frame lines by their
tokens and parse times, IDs and data bytes column by column with lookup
tables over the bytes (:func:`integer`, :func:`decimal`).  What they read,
and what they skip, is what python-can's readers read and skip; its
readers are the reference the tests compare these parsers with.

A line that looks like a frame but does not parse is one error naming its
line number.  The end of the file is checked: an ASC trace must end with
``End TriggerBlock``, a candump or TRC trace with a line break; a trace
that does not is cut, and its last line, which may be cut inside a data
byte, is left out with a warning.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from ...files import excerpt
from .frames import Frames

#: Bytes read at a time (whole lines of it parsed at once).
CHUNK = 4 << 20
#: The line Vector's loggers end every ASC trace with.
ASC_END = b"End TriggerBlock"
#: How messages name each format.
NAMES = {"asc": "ASC", "candump": "candump", "trc": "TRC"}
#: CAN FD data length of each DLC (0 .. 15).
FD_LENGTHS = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)

# byte classes: 0 white space, 1 text, 2 line break
_CLASS = np.ones(256, np.uint8)
_CLASS[[9, 11, 12, 13, 32]] = 0
_CLASS[10] = 2
_CLASS[0] = 0  # a NUL (a zeroed region) separates tokens; the token it leaves is refused by its parser
#: The value of each byte as a digit of base 16 (255: not a digit); decimal digits are its values below 10.
DIGIT = np.full(256, 255, np.uint8)
DIGIT[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10)
DIGIT[np.frombuffer(b"abcdef", np.uint8)] = np.arange(10, 16)
DIGIT[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
_POW10 = 10 ** np.arange(19, dtype=np.uint64)
#: The bytes of a regular expression's ``\\w`` in ASCII: letters, digits, ``_``.
WORD = np.zeros(256, bool)
WORD[np.frombuffer(b"_0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ", np.uint8)] = True
#: The decimal digits.
DIGITS = DIGIT < 10


class Lines:
    """The non-empty lines of a chunk of whole lines, as whitespace-separated tokens.

    Attributes
    ----------
    buf : ndarray of uint8
        The chunk's bytes.
    first : ndarray of int64, shape (lines,)
        Index of each line's first token.
    count : ndarray of int64, shape (lines,)
        Tokens of each line.
    start, end : ndarray of int64, shape (tokens,)
        Byte range of each token in ``buf``.
    """

    def __init__(self, buf: np.ndarray, *, line: int, path: Path, fmt: str):
        self.buf, self.line, self.path, self.fmt = buf, line, path, fmt
        cls = _CLASS[buf]
        change = np.flatnonzero(cls[1:] != cls[:-1]) + 1
        runs = np.concatenate((np.zeros(1, np.int64), change))
        kind = cls[runs]
        text = kind == 1
        run_end = np.append(change, buf.size)
        self.start, self.end = runs[text], run_end[text]
        breaks = np.cumsum(kind == 2)[text]  # line breaks before each token: equal within a line
        new = np.ones(breaks.size, bool)
        new[1:] = breaks[1:] != breaks[:-1]
        self.first = np.flatnonzero(new)
        self.count = np.diff(np.append(self.first, breaks.size))

    def __len__(self) -> int:
        return int(self.first.size)

    def tok(self, rows: np.ndarray, k: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Byte range of token ``k`` (a number, or one per row) of the lines ``rows``; empty where a line has fewer."""
        k = np.broadcast_to(np.asarray(k, np.int64), rows.shape)
        has = k < self.count[rows]
        at = np.where(has, self.first[rows] + k, 0)
        return np.where(has, self.start[at], 0), np.where(has, self.end[at], 0)

    def toks(self, rows: np.ndarray, k0: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Byte ranges ``(len(rows), width)`` of tokens ``k0, k0 + 1, ...`` of each line; empty past its last."""
        k = np.asarray(k0, np.int64).reshape(-1, 1) + np.arange(width)
        has = k < self.count[rows, None]
        at = np.where(has, self.first[rows, None] + k, 0)
        return np.where(has, self.start[at], 0), np.where(has, self.end[at], 0)

    def number(self, row: int) -> int:
        """The line number in the file of line ``row``."""
        return self.line + int(np.count_nonzero(self.buf[: self.start[self.first[row]]] == 10))

    def fail(self, row: int, why: str) -> InputFileError:
        """The error for line ``row``: its number, ``why``, and a short excerpt of it."""
        s = int(self.start[self.first[row]])
        text = self.buf[s : s + 200].tobytes().split(b"\n", 1)[0].decode("latin-1")
        return InputFileError(f"{self.path}: line {self.number(row)}: {why}, not a readable {NAMES[self.fmt]} "
                              f"frame line: {excerpt(text)}")  # fmt: skip


def window(buf: np.ndarray, s: np.ndarray, e: np.ndarray, width: int, *, right: bool = False) -> np.ndarray:
    """The first (or, ``right``, last) ``width`` bytes of each token, ``(n, width)``; 0 outside the token."""
    j = np.arange(width)
    idx = (e[:, None] - width + j) if right else (s[:, None] + j)
    inside = (idx >= s[:, None]) & (idx < e[:, None])
    return np.where(inside, buf[np.clip(idx, 0, max(buf.size - 1, 0))], 0).astype(np.uint8)


def is_word(buf: np.ndarray, s: np.ndarray, e: np.ndarray, word: bytes, *, prefix: bool = False,
            fold: bool = True) -> np.ndarray:  # fmt: skip
    """Tokens that are ``word`` (or, ``prefix``, start with it); ``fold``: letters in either case."""
    w = np.frombuffer(word.lower() if fold else word, np.uint8)
    got = window(buf, s, e, w.size)
    if fold:
        got = np.where(np.frombuffer(word, np.uint8) >= 64, got | 0x20, got)
    same = np.all(got == w, axis=1)
    return same & ((e - s >= w.size) if prefix else (e - s == w.size))


def integer(buf: np.ndarray, s: np.ndarray, e: np.ndarray, base: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Tokens as integers of ``base`` (10 or 16) of 1 to ``width`` digits: values (int64) and which parse."""
    d = DIGIT[window(buf, s, e, width, right=True)]
    n = e - s
    inside = np.arange(width) >= (width - n[:, None])
    ok = (n >= 1) & (n <= width) & np.all(~inside | (d < base), axis=1)
    weights = (np.uint64(base) ** np.arange(width - 1, -1, -1, dtype=np.uint64)).astype(np.uint64)
    value = (np.where(inside & (d < base), d, 0).astype(np.uint64) * weights).sum(axis=1, dtype=np.uint64)
    return np.where(ok, value, 0).astype(np.int64), ok


def decimal(buf: np.ndarray, s: np.ndarray, e: np.ndarray, scale: int, *,
            dot: bool = True, width: int = 24) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Tokens ``123.456`` as integers in units of ``10**-scale``: values (int64) and which parse.

    Digits past the ``scale``-th after the point are dropped; ``dot``: the
    point and digits on both sides are required, else a point is optional.
    """
    c = window(buf, s, e, width)
    n = e - s
    j = np.arange(width)
    inside = j < n[:, None]
    is_dot = (c == 46) & inside
    d = DIGIT[c]
    digit = inside & (d < 10)
    dots = is_dot.sum(axis=1)
    q = np.where(dots > 0, np.argmax(is_dot, axis=1), n)  # where the point is (or the end)
    ok = (n >= 1) & (n <= width) & np.all(~inside | digit | is_dot, axis=1) & (dots <= 1) & (q >= 1)
    ok &= (q + scale <= 19)  # fits in 64 bits
    if dot:
        ok &= (dots == 1) & (q < n - 1)
    else:
        ok &= (dots == 0) | (q < n - 1)
    exp = np.where(j < q[:, None], q[:, None] - 1 - j + scale, scale - (j - q[:, None]))
    use = digit & (exp >= 0) & (exp <= 18)
    value = (np.where(use, d, 0).astype(np.uint64) * _POW10[np.clip(exp, 0, 18)]).sum(axis=1, dtype=np.uint64)
    ok &= value < np.uint64(1 << 63)
    return np.where(ok, value, 0).astype(np.int64), ok


def token_bytes(lines: Lines, row: int, k: int) -> bytes:
    """Token ``k`` of line ``row`` as bytes (for the few names a file has: headers, interfaces)."""
    s, e = lines.tok(np.array([row]), k)
    return lines.buf[int(s[0]) : int(e[0])].tobytes()


class Collector:
    """The frames of a trace, gathered chunk by chunk.

    The parsers :meth:`add` columns; bus names are given per chunk (a few)
    with each frame's index into them.
    """

    def __init__(self) -> None:
        self.parts: list[tuple] = []
        self.buses: dict[str, int] = {}
        self.skipped = {"error frames": 0, "remote frames": 0}

    def add(self, *, time_ns, ids, extended, bus, names: list[str], length, data) -> None:
        """One chunk's data frames; ``bus`` indexes ``names``."""
        remap = np.asarray([self.buses.setdefault(n, len(self.buses)) for n in names] or [0], dtype=np.int64)
        self.parts.append((time_ns.astype(np.int64), ids.astype(np.uint32), extended.astype(bool),
                           remap[bus], length.astype(np.uint8), data))  # fmt: skip

    def frames(self, origin_ns: int | None) -> Frames:
        """The :class:`Frames`, buses in order (numbers first, ``1, 2, 10``, then names)."""
        cols = list(zip(*self.parts)) if self.parts else [[np.empty(0, t)] for t in (np.int64, np.uint32, bool,
                                                                                     np.int64, np.uint8)] + [[]]
        wide = any(d.shape[1] > 8 for d in cols[5])
        blocks = [np.pad(d, ((0, 0), (0, 64 - d.shape[1]))) if wide and d.shape[1] < 64 else d for d in cols[5]]
        data = np.concatenate(blocks) if blocks else np.empty((0, 8), np.uint8)
        names = list(self.buses)
        ordered = sorted(names, key=lambda n: (not n.isdigit(), int(n) if n.isdigit() else 0, n))
        order = np.asarray([ordered.index(n) for n in names] or [0], dtype=np.int16)
        bus = np.concatenate(cols[3])
        return Frames(time_ns=np.concatenate(cols[0]), ids=np.concatenate(cols[1]), extended=np.concatenate(cols[2]),
                      bus=order[bus] if bus.size else bus.astype(np.int16), buses=ordered,
                      length=np.concatenate(cols[4]), data=data, origin_ns=origin_ns,
                      skipped={k: v for k, v in self.skipped.items() if v})  # fmt: skip


def gather_bytes(lines: Lines, rows: np.ndarray, k0: np.ndarray, n: np.ndarray, width: int, base: int,
                 digits: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Data bytes, one a token: tokens ``k0 .. k0 + n - 1`` of each line as ``(len(rows), width)`` uint8.

    Returns the payloads (zero past ``n``) and the rows whose bytes all parse
    (numbers of 1 to ``digits`` digits of ``base``, at most 255).
    """
    s, e = lines.toks(rows, k0, width)
    used = np.arange(width) < n[:, None]
    v, ok = integer(lines.buf, s.ravel(), e.ravel(), base, digits)
    v, ok = v.reshape(s.shape), ok.reshape(s.shape)
    good = np.all(~used | (ok & (v <= 255)), axis=1)
    return np.where(used, v, 0).astype(np.uint8), good


def first_bad(lines: Lines, *checks: tuple[np.ndarray, np.ndarray, str]) -> None:
    """Raise the error of the first line that fails a check ``(rows, bad, why)``, if any."""
    found = [(int(rows[np.argmax(bad)]), why) for rows, bad, why in checks if bad.any()]
    if found:
        raise lines.fail(*min(found))


def is_all(buf: np.ndarray, s: np.ndarray, e: np.ndarray, table: np.ndarray, width: int) -> np.ndarray:
    """Tokens of 1 to ``width`` bytes that are all ``table`` bytes (a boolean lookup table of 256)."""
    n = e - s
    inside = np.arange(width) < n[:, None]
    return (n >= 1) & (n <= width) & np.all(~inside | table[window(buf, s, e, width)], axis=1)


def read_text(path: Path, fmt: str, notes: list[str], parser: Callable[[Path, bytes], object]) -> Frames:
    """The frames of the text trace ``path`` of ``fmt``, chunk by chunk, the end of the file checked.

    ``parser(path, head)`` makes the format's parser from the first bytes of
    the file (its header); the parser is called with each chunk's
    :class:`Lines` and the :class:`Collector`, and its ``origin_ns`` is the
    frames' origin.
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        fh.seek(max(0, size - 256))
        tail = fh.read()
        fh.seek(0)
        cut = (ASC_END not in tail) if fmt == "asc" else bool(tail) and not tail.endswith(b"\n")
        head = fh.read(1 << 16)
        fh.seek(0)
        parse = parser(path, head)
        out = Collector()
        line, rest, partial = 1, b"", b""
        while True:
            block = fh.read(CHUNK)
            data = rest + block
            if not block:
                partial = data  # after the last line break: a line cut short, or nothing
                break
            k = data.rfind(b"\n") + 1
            whole, rest = data[:k], data[k:]
            if whole:
                parse(Lines(np.frombuffer(whole, np.uint8), line=line, path=path, fmt=fmt), out)
                line += whole.count(b"\n")
    if partial.strip() and not cut:  # an ASC trace with its closing line and text after it
        parse(Lines(np.frombuffer(partial, np.uint8), line=line, path=path, fmt=fmt), out)
    frames = out.frames(parse.origin_ns)
    if cut:
        _note_cut(path, fmt, frames, notes, partial=bool(partial.strip()))
    return frames


def _note_cut(path: Path, fmt: str, frames: Frames, notes: list[str], *, partial: bool) -> None:
    """The warning for a trace without its end: its last line, if cut short, was not read."""
    why = f"no '{ASC_END.decode()}' line at its end" if fmt == "asc" else "it ends inside a line"
    end = f" up to t = {(int(frames.time_ns[-1]) - int(frames.time_ns[0])) / 1e9:.6g} s" if len(frames) else ""
    if partial:
        notes.append(f"{path}: truncated {NAMES[fmt]} file ({why}): read the {len(frames)} frames before its last "
                     f"line{end}; the last line, which may be cut, left out")  # fmt: skip
    else:
        notes.append(f"{path}: truncated {NAMES[fmt]} file ({why}): read its {len(frames)} frames{end}, "
                     f"up to its last line break")  # fmt: skip


__all__ = ["ASC_END", "CHUNK", "Collector", "DIGITS", "FD_LENGTHS", "Lines", "decimal", "first_bad", "gather_bytes", "integer",
           "is_all", "is_word", "WORD", "read_text", "token_bytes", "window"]  # fmt: skip
