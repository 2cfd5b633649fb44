"""Vector ASC traces, parsed with numpy (see :mod:`.text`).

The lines read are those python-can's :class:`can.ASCReader` reads:

- ``TIME CH ID Rx|Tx d DLC BYTES...`` a CAN frame (``ID`` ending in ``x``
  an extended one; at most 8 bytes whatever the DLC; anything after the
  bytes, ``Length = ...``, ignored), ``TIME CH ID Rx|Tx r [DLC]`` a remote
  frame, ``TIME CH ErrorFrame ...`` an error frame;
- ``TIME CANFD CH Rx|Tx ID [NAME] BRS ESI DLC LENGTH BYTES...`` a CAN FD
  frame (``LENGTH`` 0: a remote frame), ``TIME CANFD CH Rx|Tx ErrorFrame``;
- every other line (the header, comments, ``Start of measurement``,
  statistics, chip states, J1939 transport lines) is skipped.

``base hex`` or ``base dec`` in the header gives the base of IDs, DLCs and
bytes; ``timestamps relative`` (each time counts from the line before),
unlike python-can, is summed up to times from the start.  Times are
seconds from the start of the measurement, read to the nanosecond; the
header's date is local time without a zone, so the trace has no absolute
origin.  Channels are the file's numbers (from 1).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .text import DIGITS, FD_LENGTHS, WORD, Collector, Lines, decimal, first_bad, gather_bytes, integer, is_all, is_word

_BASE = re.compile(rb"^[ \t]*base[ \t]+(hex|dec)(?:[ \t]+timestamps[ \t]+(absolute|relative))?", re.M | re.I)


class AscParser:
    """The parser of one ASC trace: the header's base and time stamp mode, the running time of relative stamps."""

    origin_ns = None

    def __init__(self, path: Path, head: bytes):
        m = _BASE.search(head)
        self.base = 10 if m and m.group(1).lower() == b"dec" else 16
        self.delta = bool(m and m.group(2) and m.group(2).lower() == b"relative")
        self.clock = 0  # [ns] the last time stamp, when each counts from the one before

    def __call__(self, lines: Lines, out: Collector) -> None:
        buf = lines.buf
        t, has_t = decimal(buf, *lines.tok(None, 0), 9)
        if self.delta:
            t = self.clock + np.cumsum(np.where(has_t, t, 0))
            self.clock = int(t[-1]) if t.size else self.clock
        s1, e1 = lines.tok(None, 1)
        s2, e2 = lines.tok(None, 2)
        s3, e3 = lines.tok(None, 3)
        chan, is_chan = integer(buf, s1, e1, 10, 9)
        error2 = is_word(buf, s2, e2, b"errorframe", prefix=True)
        rx_tx = is_word(buf, s3, e3, b"rx", prefix=True) | is_word(buf, s3, e3, b"tx", prefix=True)
        classic = has_t & is_chan & (error2 | rx_tx)  # and the ID a word: see _classic
        fd = has_t & is_word(buf, s1, e1, b"CANFD", fold=False)
        rows = np.flatnonzero(classic)
        parts = [self._classic(lines.subset(rows), rows, chan[rows], out)]
        rows = np.flatnonzero(fd)
        parts.append(self._fd(lines.subset(rows), rows, out))
        parts = [p for p in parts if p is not None]
        if not parts:
            return
        at = np.concatenate([p[0] for p in parts])
        order = np.argsort(at, kind="stable")
        width = max(p[5].shape[1] for p in parts)
        data = np.concatenate([np.pad(p[5], ((0, 0), (0, width - p[5].shape[1]))) for p in parts])[order]
        ch = np.concatenate([p[4] for p in parts])[order]
        names, bus = np.unique(ch, return_inverse=True)
        out.add(time_ns=t[at[order]], ids=np.concatenate([p[1] for p in parts])[order],
                extended=np.concatenate([p[2] for p in parts])[order], bus=bus.ravel(),
                names=[str(int(n)) for n in names], length=np.concatenate([p[3] for p in parts])[order],
                data=data)  # fmt: skip

    def _id(self, buf: np.ndarray, s: np.ndarray, e: np.ndarray):
        """The IDs of the tokens ``s:e``: values, extended (an ``x`` at the end), which parse."""
        last = buf[np.maximum(e - 1, 0)]
        ext = ((last | 0x20) == ord("x")) & (e > s)
        value, ok = integer(buf, s, e - ext, self.base, 8 if self.base == 16 else 10)
        return value, ext, ok & (value <= 0x1FFFFFFF)

    def _classic(self, lines: Lines, at: np.ndarray, chan: np.ndarray, out: Collector):
        """CAN frames (``TIME CH ID Rx d DLC BYTES``) of ``lines`` (lines ``at`` of the chunk); remote and error
        frames counted."""
        if at.size == 0:
            return None
        buf = lines.buf
        s2, e2 = lines.tok(None, 2)
        error = is_word(buf, s2, e2, b"errorframe", prefix=True)
        remote = ~error & ((buf[lines.tok(None, 4)[0]] | 0x20) == ord("r")) & (lines.count >= 5)
        out.skipped["error frames"] += int(error.sum())
        out.skipped["remote frames"] += int(remote.sum())
        keep = ~error & ~remote
        ident, ext, id_ok = self._id(buf, s2[keep], e2[keep])
        if not id_ok.all():  # python-can's pattern: a line whose ID is not a word is no frame line (a statistic)
            word = is_all(buf, s2[keep], e2[keep], WORD, 16)
            keep[np.flatnonzero(keep)[~word & ~id_ok]] = False
            ident, ext, id_ok = ident[word | id_ok], ext[word | id_ok], id_ok[word | id_ok]
        rows = np.flatnonzero(keep)
        count = lines.count[rows]
        dlc, dlc_ok = integer(buf, *lines.tok(rows, 5), self.base, 3)
        n = np.minimum(np.minimum(FD_LENGTHS[np.minimum(dlc, 15)], 8), np.maximum(count - 6, 0))
        data, data_ok = gather_bytes(lines, rows, np.full(rows.size, 6), n, 8, self.base, 2 if self.base == 16 else 3)
        first_bad(lines, (rows, count < 6, "no DLC"), (rows, ~id_ok, "no CAN ID"),
                  (rows, ~dlc_ok, "no DLC"), (rows, ~data_ok, "a data byte that does not parse"))  # fmt: skip
        return at[rows], ident, ext, n, chan[rows], data

    def _fd(self, lines: Lines, at: np.ndarray, out: Collector):
        """CAN FD frames (``TIME CANFD CH Rx ID [NAME] BRS ESI DLC LENGTH BYTES``) of ``lines`` (lines ``at`` of the
        chunk); remote and error frames counted."""
        if at.size == 0:
            return None
        buf = lines.buf
        chan, chan_ok = integer(buf, *lines.tok(None, 2), 10, 9)
        error = is_word(buf, *lines.tok(None, 4), b"errorframe", prefix=True)
        out.skipped["error frames"] += int(error.sum())
        first_bad(lines, (np.arange(at.size), ~chan_ok, "no channel number"))
        rows = np.flatnonzero(~error)
        named = ~is_all(buf, *lines.tok(rows, 5), DIGITS, 9)
        k = 7 + named  # the DLC's token
        _, dlc_ok = integer(buf, *lines.tok(rows, k), self.base, 2)
        length, len_ok = integer(buf, *lines.tok(rows, k + 1), 10, 2)
        ident, ext, id_ok = self._id(buf, *lines.tok(rows, 4))
        first_bad(lines, (rows, ~id_ok, "no CAN ID"), (rows, ~dlc_ok, "no DLC"),
                  (rows, ~len_ok | (length > 64), "no data length (0 to 64)"))  # fmt: skip
        remote = length == 0
        out.skipped["remote frames"] += int(remote.sum())
        keep = ~remote
        rows, k, length, ident, ext = rows[keep], k[keep], length[keep], ident[keep], ext[keep]
        n = np.minimum(length, np.maximum(lines.count[rows] - (k + 2), 0))
        data, data_ok = gather_bytes(lines, rows, k + 2, n, 64, self.base, 2 if self.base == 16 else 3)
        first_bad(lines, (rows, ~data_ok, "a data byte that does not parse"))
        return at[rows], ident, ext, n, chan[rows], data


__all__ = ["AscParser"]
