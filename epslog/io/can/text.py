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
#: The longest line read [bytes]: a trace's lines are a few hundred bytes.
MAX_LINE = 1 << 20
#: The line Vector's loggers end every ASC trace with.
ASC_END = b"End TriggerBlock"
#: How messages name each format.
NAMES = {"asc": "ASC", "candump": "candump", "trc": "TRC"}
#: CAN FD data length of each DLC (0 .. 15).
FD_LENGTHS = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)

#: Spaces after each chunk: reading a few bytes past a token's start never leaves the buffer.
PAD = 256
#: The value of each byte as a digit of base 16 (255: not a digit); decimal digits are its values below 10.
DIGIT = np.full(256, 255, np.uint8)
DIGIT[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10)
DIGIT[np.frombuffer(b"abcdef", np.uint8)] = np.arange(10, 16)
DIGIT[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
#: The decimal digits.
DIGITS = DIGIT < 10
#: The bytes of a regular expression's ``\\w`` in ASCII: letters, digits, ``_``.
WORD = np.zeros(256, bool)
WORD[np.frombuffer(b"_0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ", np.uint8)] = True


class Lines:
    """The non-empty lines of a chunk of whole lines, as tokens: runs of bytes above 32 (space).

    Attributes
    ----------
    buf : ndarray of uint8
        The chunk's bytes, :data:`PAD` spaces after them.
    first : ndarray of int64, shape (lines,)
        Index of each line's first token.
    count : ndarray of int64, shape (lines,)
        Tokens of each line.
    start, end : ndarray of int64, shape (tokens,)
        Byte range of each token in ``buf``.
    """

    def __init__(self, data: bytes, *, line: int, path: Path, fmt: str):
        if not data.endswith(b"\n"):
            data += b"\n"
        buf = np.frombuffer(data + b" " * PAD, np.uint8)
        self.buf, self.line, self.path, self.fmt = buf, line, path, fmt
        text = buf > 32
        edges = np.flatnonzero(text[:-1] != text[1:]) + 1  # token starts and ends, alternating (spaces at the end)
        if text[0]:
            edges = np.concatenate((np.zeros(1, np.int64), edges))
        self.start, self.end = np.ascontiguousarray(edges[0::2]), np.ascontiguousarray(edges[1::2])
        begins = np.concatenate((np.zeros(1, np.int64), np.flatnonzero(buf == 10) + 1))
        at = np.searchsorted(self.start, begins)
        count = np.diff(at)
        full = count > 0
        self.first, self.count = at[:-1][full], count[full]
        self.blank = buf.size - PAD  # a space: the empty token of a line without token k

    def __len__(self) -> int:
        return int(self.first.size)

    def subset(self, rows: np.ndarray) -> Lines:
        """The lines ``rows`` of these (the same chunk and tokens, line ``i`` of it line ``rows[i]`` of these)."""
        sub = object.__new__(Lines)
        sub.__dict__.update(self.__dict__)
        sub.first, sub.count = self.first[rows], self.count[rows]
        return sub

    def tok(self, rows: np.ndarray | None, k: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Byte range of token ``k`` (a number, or one per row) of the lines ``rows`` (None: all); empty where a
        line has fewer."""
        count, first = (self.count, self.first) if rows is None else (self.count[rows], self.first[rows])
        has = k < count
        if has.all():
            at = first + k
            return self.start[at], self.end[at]
        at = np.where(has, first + k, 0)
        return np.where(has, self.start[at], self.blank), np.where(has, self.end[at], self.blank)

    def toks(self, rows: np.ndarray, k0: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Byte ranges ``(len(rows), width)`` of tokens ``k0, k0 + 1, ...`` of each line; empty past its last."""
        k = np.asarray(k0, np.int64).reshape(-1, 1) + np.arange(width)
        has = k < self.count[rows, None]
        at = np.where(has, self.first[rows, None] + k, 0)
        return np.where(has, self.start[at], self.blank), np.where(has, self.end[at], self.blank)

    def number(self, row: int) -> int:
        """The line number in the file of line ``row``."""
        return self.line + int(np.count_nonzero(self.buf[: self.start[self.first[row]]] == 10))

    def fail(self, row: int, why: str) -> InputFileError:
        """The error for line ``row``: its number, ``why``, and a short excerpt of it."""
        s = int(self.start[self.first[row]])
        text = self.buf[s : s + 200].tobytes().split(b"\n", 1)[0].decode("latin-1")
        return InputFileError(f"{self.path}: line {self.number(row)}: {why}, not a readable {NAMES[self.fmt]} "
                              f"frame line: {excerpt(text)}")  # fmt: skip


def spans(buf: np.ndarray, s: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes from each of ``s``, ``(len(s), width)`` (a row each of a sliding view: no index per byte)."""
    return np.lib.stride_tricks.sliding_window_view(buf, width)[s]


def _longest(n: np.ndarray, width: int) -> int:
    return min(width, int(n.max())) if n.size else 0


def window(buf: np.ndarray, s: np.ndarray, e: np.ndarray, width: int) -> np.ndarray:
    """The first ``width`` bytes of each token, ``(n, width)``; 0 past its end (``width`` at most :data:`PAD`)."""
    return np.where(np.arange(width) < (e - s)[:, None], spans(buf, s, width), 0).astype(np.uint8)


def is_word(buf: np.ndarray, s: np.ndarray, e: np.ndarray, word: bytes, *, prefix: bool = False,
            fold: bool = True) -> np.ndarray:  # fmt: skip
    """Tokens that are ``word`` (or, ``prefix``, start with it); ``fold``: letters in either case."""
    w = word.lower() if fold else word
    same = (e - s >= len(w)) if prefix else (e - s == len(w))
    rows = np.flatnonzero(same)
    for k, ch in enumerate(w):
        c = buf[s[rows] + k]
        if fold and ch >= 64:
            c = c | 0x20
        rows = rows[c == ch]
    out = np.zeros(s.size, bool)
    out[rows] = True
    return out


def is_all(buf: np.ndarray, s: np.ndarray, e: np.ndarray, table: np.ndarray, width: int) -> np.ndarray:
    """Tokens of 1 to ``width`` bytes that are all ``table`` bytes (a boolean lookup table of 256)."""
    n = e - s
    ok = (n >= 1) & (n <= width)
    for k in range(_longest(n, width)):
        ok &= (k >= n) | table[buf[s + k]]
    return ok


def _groups(n: np.ndarray, width: int):
    """The token lengths 1 .. ``width`` of ``n`` and the indices of the tokens of each length."""
    order = np.argsort(n, kind="stable")
    sizes = np.bincount(n.clip(0, width + 1), minlength=width + 2)
    ends = np.cumsum(sizes)
    for length in range(1, width + 1):
        if sizes[length]:
            yield length, order[ends[length] - sizes[length] : ends[length]]


def integer(buf: np.ndarray, s: np.ndarray, e: np.ndarray, base: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Tokens as integers of ``base`` (10 or 16) of 1 to ``width`` digits: values (int64) and which parse.

    Tokens of one length are read at once: their digits as a matrix, times
    the powers of the base.
    """
    n = e - s
    value = np.zeros(n.size, np.int64)
    ok = np.zeros(n.size, bool)
    for length, at in _groups(n, width):
        d = DIGIT[spans(buf, s[at], length)]
        good = np.all(d < base, axis=1)
        powers = np.int64(base) ** np.arange(length - 1, -1, -1, dtype=np.int64)
        value[at] = np.where(good, np.where(d < base, d, 0).astype(np.int64) @ powers, 0)
        ok[at] = good
    return value, ok


def decimal(buf: np.ndarray, s: np.ndarray, e: np.ndarray, scale: int, *,
            dot: bool = True, width: int = 24) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Tokens ``123.456`` as integers in units of ``10**-scale``: values (int64) and which parse.

    Digits past the ``scale``-th after the point are dropped; ``dot``: the
    point and digits on both sides are required, else a point is optional
    (with digits after it).  Tokens of one length and one place of the
    point are read at once, as :func:`integer` reads them.
    """
    n = e - s
    value = np.zeros(n.size, np.int64)
    ok = np.zeros(n.size, bool)
    for length, at in _groups(n, width):
        c = spans(buf, s[at], length)
        point = c == 46
        q = np.where(point.any(axis=1), np.argmax(point, axis=1), length)
        for where in np.unique(q):
            sub = at[q == where]
            value[sub], ok[sub] = _decimal_at(c[q == where], int(where), scale, dot)
    return value, ok


def _decimal_at(c: np.ndarray, q: int, scale: int, dot: bool) -> tuple[np.ndarray, np.ndarray]:
    """Tokens ``c`` (n, length) with their point at ``q`` (``length``: none) as :func:`decimal` reads them."""
    length = c.shape[1]
    j = np.arange(length)
    digit_at = j != q
    d = DIGIT[c]
    good = np.all((d < 10) | ~digit_at, axis=1)
    frac = length - q - 1 if q < length else 0
    if q < 1 or q + scale > 19 or (q < length and frac == 0) or (dot and q == length):
        return np.zeros(c.shape[0], np.int64), np.zeros(c.shape[0], bool)
    exp = np.where(j < q, q - 1 - j + scale, scale - (j - q))
    weights = np.where(digit_at & (exp >= 0), np.uint64(10) ** np.clip(exp, 0, 19).astype(np.uint64), 0)
    v = np.where(digit_at & (d < 10), d, 0).astype(np.uint64) @ weights.astype(np.uint64)
    good &= v < np.uint64(1 << 63)
    return np.where(good, v, 0).astype(np.int64), good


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
                           remap[bus].astype(np.int16), length.astype(np.uint8), data))  # fmt: skip

    def frames(self, origin_ns: int | None) -> Frames:
        """The :class:`Frames`, buses in order (numbers first, ``1, 2, 10``, then names)."""
        cols = list(zip(*self.parts)) if self.parts else [[np.empty(0, t)] for t in (np.int64, np.uint32, bool,
                                                                                     np.int16, np.uint8)] + [[]]
        length = np.concatenate(cols[4])
        width = 64 if length.size and int(length.max()) > 8 else 8  # classic CAN: (n, 8), as python-can's payloads
        blocks = [np.pad(d, ((0, 0), (0, 64 - d.shape[1]))) if d.shape[1] < width else d[:, :width] for d in cols[5]]
        data = np.concatenate(blocks) if blocks else np.empty((0, 8), np.uint8)
        names = list(self.buses)
        ordered = sorted(names, key=lambda n: (not n.isdigit(), int(n) if n.isdigit() else 0, n))
        order = np.asarray([ordered.index(n) for n in names] or [0], dtype=np.int16)
        bus = np.concatenate(cols[3])
        return Frames(time_ns=np.concatenate(cols[0]), ids=np.concatenate(cols[1]), extended=np.concatenate(cols[2]),
                      bus=order[bus] if bus.size else bus, buses=ordered,
                      length=length, data=data, origin_ns=origin_ns,
                      skipped={k: v for k, v in self.skipped.items() if v})  # fmt: skip


def gather_bytes(lines: Lines, rows: np.ndarray, k0: np.ndarray, n: np.ndarray, width: int, base: int,
                 digits: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Data bytes, one a token: tokens ``k0 .. k0 + n - 1`` of each line as ``(len(rows), width)`` uint8.

    Returns the payloads (zero past ``n``) and the rows whose bytes all parse
    (numbers of 1 to ``digits`` digits of ``base``, at most 255).  Hex bytes
    written as loggers write them, two digits and one space each, are read
    at their places from the first; the other rows token by token.
    """
    buf = lines.buf
    out = np.zeros((rows.size, width), np.uint8)
    good = np.ones(rows.size, bool)
    slow = np.arange(rows.size)
    top = _longest(n, width)
    if not top:
        return out, good
    if base == 16:
        p, _ = lines.tok(rows, k0)
        cells = spans(buf, p, 3 * top).reshape(-1, top, 3)
        hi, lo = DIGIT[cells[:, :, 0]], DIGIT[cells[:, :, 1]]
        used = np.arange(top) < n[:, None]
        fast = np.all(~used | ((hi < 16) & (lo < 16) & (cells[:, :, 2] <= 32)), axis=1)
        out[:, :top] = np.where(used, (hi << 4) | lo, 0)
        slow = np.flatnonzero(~fast)
    if slow.size:
        s, e = lines.toks(rows[slow], k0[slow], width)
        used = np.arange(width) < n[slow, None]
        v, ok = integer(buf, s.ravel(), e.ravel(), base, digits)
        v, ok = v.reshape(s.shape), ok.reshape(s.shape)
        good[slow] = np.all(~used | (ok & (v <= 255)), axis=1)
        out[slow] = np.where(used, v, 0).astype(np.uint8)
    return out, good


def first_bad(lines: Lines, *checks: tuple[np.ndarray, np.ndarray, str]) -> None:
    """Raise the error of the first line that fails a check ``(rows, bad, why)``, if any."""
    found = [(int(rows[np.argmax(bad)]), why) for rows, bad, why in checks if bad.any()]
    if found:
        raise lines.fail(*min(found))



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
            if len(rest) > MAX_LINE:
                at = line + whole.count(b"\n")
                raise InputFileError(f"{path}: line {at}: longer than {MAX_LINE >> 20} MB, not a line of a "
                                     f"{NAMES[fmt]} trace")  # fmt: skip
            if whole:
                parse(Lines(whole, line=line, path=path, fmt=fmt), out)
                line += whole.count(b"\n")
    if partial.strip() and not cut:  # an ASC trace with its closing line and text after it
        parse(Lines(partial, line=line, path=path, fmt=fmt), out)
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
           "is_all", "is_word", "WORD", "read_text", "spans", "window"]  # fmt: skip
