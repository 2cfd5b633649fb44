"""candump ``-l`` logs, parsed with numpy (see :mod:`.text`).

Every line is ``(TIME) IFACE FRAME`` with an optional ``R`` or ``T``
(received, sent) after it, as python-can's :class:`can.CanutilsLogReader`
reads it:

- ``ID#BYTES`` a CAN frame, hex bytes without spaces; an ID of more than 3
  hex digits is extended;
- ``ID#R`` (``ID#R4``) a remote frame;
- ``ID##FBYTES`` a CAN FD frame with its flags digit ``F``;
- an 8-digit ID with SocketCAN's error flag (``0x20000000``) an error
  frame; python-can counts only bus errors (``0x20000080``) so, and reads
  the other error classes as extended data frames.

Times are the seconds since 1970 the log writes, read to the nanosecond.
Buses are the interface names (``can0``).  A line of any other shape is an
error naming it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .text import DIGIT, Collector, Lines, decimal, first_bad, integer, spans, window

_HASH = ord("#")


class CandumpParser:
    """The parser of one candump log (times since 1970)."""

    origin_ns = 0

    def __init__(self, path: Path, head: bytes):
        """A candump log has no header: every line is a frame (``path``, ``head`` as the other parsers take them)."""

    def __call__(self, lines: Lines, out: Collector) -> None:
        buf, rows = lines.buf, np.arange(len(lines))
        count = lines.count
        s3, e3 = lines.tok(rows, 3)
        flag_ok = (e3 - s3 == 1) & np.isin(buf[s3] | 0x20, (ord("r"), ord("t")))
        first_bad(lines, (rows, (count < 3) | (count > 4) | ((count == 4) & ~flag_ok),
                          "not '(TIME) IFACE ID#DATA'"))  # fmt: skip
        s0, e0 = lines.tok(rows, 0)
        paren = (buf[s0] == ord("(")) & (buf[np.maximum(e0 - 1, 0)] == ord(")")) & (e0 - s0 >= 3)
        t, t_ok = decimal(buf, s0 + 1, e0 - 1, 9, dot=False)
        s, e = lines.tok(rows, 2)
        pos, has_hash = _hash_at(buf, s, e)
        ident, id_ok = integer(buf, s, s + pos, 16, 8)
        first_bad(lines, (rows, ~paren | ~t_ok, "no time stamp '(SECONDS)'"),
                  (rows, ~has_hash | ~id_ok, "no CAN ID 'ID#'"))  # fmt: skip
        p = s + pos + 1
        fd = (p < e) & (buf[np.minimum(p, buf.size - 1)] == _HASH)
        flags = DIGIT[buf[np.minimum(p + 1, buf.size - 1)]]
        first_bad(lines, (rows, fd & ((p + 1 >= e) | (flags > 15)), "no CAN FD flags digit after '##'"))
        p = np.where(fd, p + 2, p)
        remote = (p < e) & ((buf[np.minimum(p, buf.size - 1)] | 0x20) == ord("r"))
        error = (ident & 0x20000000) != 0
        out.skipped["error frames"] += int(error.sum())
        out.skipped["remote frames"] += int((remote & ~error).sum())
        keep = ~error & ~remote
        rows, s, p, e, t, ident = rows[keep], s[keep], p[keep], e[keep], t[keep], ident[keep]
        chars = e - p
        data, data_ok = _hex_bytes(buf, p, chars)
        first_bad(lines, (rows, ~data_ok, "data that are not hex bytes (an even number of hex digits, at most 64 bytes)"))
        names, bus = _interfaces(lines, rows)
        out.add(time_ns=t, ids=ident & 0x1FFFFFFF, extended=pos[keep] > 3, bus=bus, names=names,
                length=chars // 2, data=data)  # fmt: skip


def _hash_at(buf: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the first ``#`` of each token is (within its first 10 bytes), and which have one."""
    pos = np.zeros(s.size, np.int64)
    left = np.arange(s.size)
    for k in range(10):
        hit = (buf[s[left] + k] == _HASH) & (k < e[left] - s[left])
        pos[left[hit]] = k
        left = left[~hit]
        if not left.size:
            break
    found = np.ones(s.size, bool)
    found[left] = False
    return pos, found


def _hex_bytes(buf: np.ndarray, p: np.ndarray, chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The payloads written as ``chars`` hex digits from ``p``, ``(n, 8)`` or ``(n, 64)``, and which parse."""
    top = min(int(chars.max()) // 2 if chars.size else 0, 64)
    data = np.zeros((p.size, 64 if top > 8 else 8), np.uint8)
    ok = (chars % 2 == 0) & (chars <= 128)
    if top:
        d = DIGIT[spans(buf, p, 2 * top)].reshape(-1, top, 2)
        used = 2 * np.arange(top) < chars[:, None]
        ok &= np.all(~used | ((d[:, :, 0] < 16) & (d[:, :, 1] < 16)), axis=1)
        data[:, :top] = np.where(used, (d[:, :, 0] << 4) | d[:, :, 1], 0)
    return data, ok


def _interfaces(lines: Lines, rows: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The interface names of ``rows`` (their second token) and each row's index into them."""
    s, e = lines.tok(rows, 1)
    first_bad(lines, (rows, e - s > 16, "an interface name longer than 16 characters"))
    if not rows.size:
        return [], np.zeros(0, np.int64)
    one = lines.buf[s[0] : e[0]]
    same = (e - s) == one.size
    for k, ch in enumerate(one):
        same &= lines.buf[s + k] == ch
    if same.all():  # one interface: the common case, without sorting names
        names, bus = [one.tobytes()], np.zeros(rows.size, np.int64)
    else:
        key = np.ascontiguousarray(window(lines.buf, s, e, 16)).view(np.dtype((np.void, 16))).ravel()
        uniq, bus = np.unique(key, return_inverse=True)
        names, bus = [u.tobytes().rstrip(b"\0") for u in uniq], bus.ravel()
    text = [n.decode("latin-1") for n in names]
    return [str(int(n)) if n.isdigit() else n for n in text], bus


__all__ = ["CandumpParser"]
