"""PEAK TRC traces, versions 1.0 to 2.1, parsed with numpy (see :mod:`.text`).

The version is the header's ``;$FILEVERSION`` (none: 1.0); lines starting
with ``;`` are comments.  Times are the ``Time Offset`` column [ms] from
the start of the trace, read to the nanosecond (the header's start time is
local time without a zone: the trace has no absolute origin); IDs of more
than 4 hex digits are extended; bytes are hex.

==========  ==========================================================
version     columns (one token each)
==========  ==========================================================
1.0         ``N) TIME ID DLC BYTES`` (ID ``FFFFFFFF``: a bus state line)
1.1         ``N) TIME TYPE ID DLC BYTES``
1.2         ``N) TIME BUS TYPE ID DLC BYTES``
1.3         ``N) TIME BUS TYPE ID - DLC BYTES``
2.0, 2.1    the header's ``;$COLUMNS`` (``N,O,T,B,I,d,R,L,D``: type ``T``,
            bus ``B``, ``L`` the DLC or ``l`` the length, bytes ``D``)
==========  ==========================================================

In 1.x a ``TYPE`` of ``Rx``/``Tx`` is a frame (``RTR`` in place of the
bytes: a remote frame), ``Error`` an error frame, anything else (``Warng``)
skipped; in 2.x ``DT`` is a CAN frame, ``FD``, ``FB``, ``FE``, ``BI`` CAN FD
frames, ``RR`` a remote frame, ``ER`` an error frame, the rest (bus states,
error counters, events) skipped.  python-can's :class:`can.TRCReader`
reads 1.2 as 1.0 (wrongly); the other versions as here.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from .text import Collector, Lines, decimal, first_bad, gather_bytes, integer, is_word

#: Token of each column of the 1.x versions: time, bus, type, ID, DLC, first byte (None: no such column).
V1 = {"1.0": (1, None, None, 2, 3, 4), "1.1": (1, None, 2, 3, 4, 5), "1.2": (1, 2, 3, 4, 5, 6),
      "1.3": (1, 2, 3, 4, 6, 7)}  # fmt: skip
_VERSION = re.compile(rb"^[ \t]*;\$FILEVERSION=([0-9.]+)", re.M)
_COLUMNS = re.compile(rb"^[ \t]*;\$COLUMNS=([A-Za-z,]+)", re.M)
_DATA_TYPES = (b"DT", b"FD", b"FB", b"FE", b"BI")


class TrcParser:
    """The parser of one TRC trace: its version and columns."""

    origin_ns = None

    def __init__(self, path: Path, head: bytes):
        m = _VERSION.search(head)
        self.version = m.group(1).decode() if m else "1.0"
        if self.version in V1:
            self.cols = None
            return
        if self.version not in ("2.0", "2.1"):
            raise InputFileError(f"{path}: TRC file version {self.version[:8]} is not read (1.0 to 2.1 are)")
        m = _COLUMNS.search(head)
        cols = m.group(1).decode().split(",") if m else []
        need = {"O", "T", "I", "D"}
        if not need <= set(cols) or not ({"L", "l"} & set(cols)) or cols[-1] != "D":
            raise InputFileError(f"{path}: a TRC {self.version} file needs a ';$COLUMNS=' line with the columns O, T, "
                                 f"I, L or l and D last (it has {','.join(cols)[:40] or 'none'})")  # fmt: skip
        self.cols = {c: i for i, c in enumerate(cols)}

    def __call__(self, lines: Lines, out: Collector) -> None:
        buf, rows = lines.buf, np.arange(len(lines))
        rows = rows[buf[lines.start[lines.first]] != ord(";")]  # comments
        if self.cols is None:
            self._v1(lines, rows, out)
        else:
            self._v2(lines, rows, out)

    def _v1(self, lines: Lines, rows: np.ndarray, out: Collector) -> None:
        k_t, k_bus, k_type, k_id, k_dlc, k_data = V1[self.version]
        buf = lines.buf
        if k_type is None:
            s, e = lines.tok(rows, k_id)
            rows = rows[~is_word(buf, s, e, b"FFFFFFFF")]  # bus state lines
            remote = is_word(buf, *lines.tok(rows, k_data), b"RTR", fold=False)
        else:
            s, e = lines.tok(rows, k_type)
            error = is_word(buf, s, e, b"Error", fold=False)
            out.skipped["error frames"] += int(error.sum())
            rows = rows[is_word(buf, s, e, b"Rx", fold=False) | is_word(buf, s, e, b"Tx", fold=False)]
            remote = is_word(buf, *lines.tok(rows, k_data), b"RTR", fold=False)
        out.skipped["remote frames"] += int(remote.sum())
        rows = rows[~remote]
        dlc, dlc_ok = integer(buf, *lines.tok(rows, k_dlc), 10, 2)
        first_bad(lines, (rows, ~dlc_ok | (dlc > 8), "no DLC (0 to 8)"),
                  (rows, lines.count[rows] < k_data + dlc, "fewer data bytes than its DLC"))  # fmt: skip
        if k_bus is None:
            bus, names = np.zeros(rows.size, np.int64), ["1"]
        else:
            bus, names = self._buses(lines, rows, k_bus)
        self._add(lines, rows, out, k_t=k_t, k_id=k_id, k_data=np.full(rows.size, k_data), n=dlc, bus=bus,
                  names=names, width=8)  # fmt: skip

    def _v2(self, lines: Lines, rows: np.ndarray, out: Collector) -> None:
        c, buf = self.cols, lines.buf
        s, e = lines.tok(rows, c["T"])
        out.skipped["error frames"] += int(is_word(buf, s, e, b"ER", fold=False).sum())
        remote = is_word(buf, s, e, b"RR", fold=False)
        out.skipped["remote frames"] += int(remote.sum())
        data = np.zeros(rows.size, bool)
        for kind in _DATA_TYPES:
            data |= is_word(buf, s, e, kind, fold=False)
        rows = rows[data]
        k = c.get("L", c.get("l"))
        dlc, dlc_ok = integer(buf, *lines.tok(rows, k), 10, 2)
        n = np.where(dlc > 0, np.maximum(lines.count[rows] - c["D"], 0), 0)
        first_bad(lines, (rows, ~dlc_ok, "no data length"), (rows, n > 64, "more than 64 data bytes"))
        if "B" in c:
            bus, names = self._buses(lines, rows, c["B"])
        else:
            bus, names = np.zeros(rows.size, np.int64), ["1"]
        self._add(lines, rows, out, k_t=c["O"], k_id=c["I"], k_data=np.full(rows.size, c["D"]), n=n, bus=bus,
                  names=names, width=64 if n.size and int(n.max()) > 8 else 8)  # fmt: skip

    @staticmethod
    def _buses(lines: Lines, rows: np.ndarray, k: int) -> tuple[np.ndarray, list[str]]:
        value, ok = integer(lines.buf, *lines.tok(rows, k), 10, 3)
        first_bad(lines, (rows, ~ok, "no bus number"))
        names, bus = np.unique(value, return_inverse=True)
        return bus.ravel(), [str(int(v)) for v in names]

    @staticmethod
    def _add(lines: Lines, rows: np.ndarray, out: Collector, *, k_t: int, k_id: int, k_data: np.ndarray,
             n: np.ndarray, bus: np.ndarray, names: list[str], width: int) -> None:  # fmt: skip
        buf = lines.buf
        t, t_ok = decimal(buf, *lines.tok(rows, k_t), 6, dot=False)
        s, e = lines.tok(rows, k_id)
        ident, id_ok = integer(buf, s, e, 16, 8)
        data, data_ok = gather_bytes(lines, rows, k_data, n, width, 16, 2)
        first_bad(lines, (rows, ~t_ok, "no time offset [ms]"), (rows, ~id_ok | (ident > 0x1FFFFFFF), "no CAN ID"),
                  (rows, ~data_ok, "a data byte that is not a hex byte"))  # fmt: skip
        out.add(time_ns=t, ids=ident, extended=(e - s) > 4, bus=bus, names=names, length=n, data=data)


__all__ = ["TrcParser"]
