"""Vector BLF traces, parsed with numpy.

A BLF file is a 144-byte ``LOGG`` header followed by ``LOBJ`` objects; the
objects that matter are ``LOG_CONTAINER`` objects (type 10) holding zlib
compressed (or stored) runs of further objects: ``CAN_MESSAGE`` (1),
``CAN_MESSAGE2`` (86), ``CAN_FD_MESSAGE`` (100) and ``CAN_FD_MESSAGE_64``
(101) frames, error frames (73) and others.  An object is padded to
``size % 4`` bytes and may continue in the next container.  The layout is
python-can's (``can/io/blf.py``), whose :class:`can.BLFReader` is the
reference the tests compare this parser with.

The containers are walked one by one (a few thousand a file); their
contents are decompressed in batches of a few MB, and the objects in a
batch found at once: every ``LOBJ`` signature is located with numpy, and
when consecutive signatures tile the batch exactly (each object ends where
the next begins, so no signature lies inside a payload) their fields are
gathered column by column.  A batch that does not tile (a signature inside
a payload, unusual padding) is walked object by object instead.
"""

from __future__ import annotations

import datetime
import mmap
import struct
import zlib
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from .frames import Frames

MAGIC = b"LOGG"
_LOBJ = 0x4A424F4C  # b"LOBJ" read as a little-endian uint32
_FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_OBJ_BASE = struct.Struct("<4sHHLL")
_CONTAINER = struct.Struct("<H6xL4x")
LOG_CONTAINER, CAN_MESSAGE, CAN_ERROR_EXT, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64 = 10, 1, 73, 86, 100, 101
_BATCH = 8 << 20
_FD_LENGTHS = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.uint8)


def _systemtime_ns(fields: tuple) -> int | None:
    year, month, _, day, hour, minute, second, ms = fields
    try:
        t = datetime.datetime(year, month, day, hour, minute, second, ms * 1000, tzinfo=datetime.UTC)
    except ValueError:
        return None  # an all-zero SYSTEMTIME: the writer did not know the wall-clock time
    return int(t.timestamp()) * 1_000_000_000 + ms * 1_000_000


_BASE = np.dtype([("sig", "<u4"), ("header_size", "<u2"), ("version", "<u2"), ("size", "<u4"), ("type", "<u4")])


def _records(buf: np.ndarray, pos: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The ``dtype`` records at ``pos`` in ``buf``: one gather of ``dtype.itemsize`` bytes an object.

    Objects at equal steps (frames of one type, nothing between them: the
    common case) are read in place, a strided view, without the gather.
    """
    if pos.size > 1:
        step = np.diff(pos)
        if step[0] >= dtype.itemsize and bool(np.all(step == step[0])):
            return np.ndarray(shape=(pos.size,), dtype=dtype, buffer=buf, offset=int(pos[0]), strides=(int(step[0]),))
    rows = buf[pos[:, None] + np.arange(dtype.itemsize)]
    return rows.view(dtype)[:, 0]


def _frame_dtype(header_size: int, how: str) -> np.dtype:
    """An object header (v1 or v2) and the fixed part of a CAN_MESSAGE(2) or CAN_FD_MESSAGE body."""
    h = header_size
    if how == "classic":
        names, offsets, size = ["ch", "flags", "dlc", "id", "data"], [0, 2, 3, 4, 8], 16
        formats = ["<u2", "u1", "u1", "<u4", ("u1", 8)]
    else:
        names, offsets, size = ["ch", "flags", "dlc", "id", "fd_flags", "valid", "data"], [0, 2, 3, 4, 13, 14, 20], 84
        formats = ["<u2", "u1", "u1", "<u4", "u1", "u1", ("u1", 64)]
    return np.dtype({"names": ["time_flags", "stamp"] + names, "formats": ["<u4", "<u8"] + formats,
                     "offsets": [16, 24] + [h + o for o in offsets], "itemsize": h + size})


def _u(buf: np.ndarray, pos: np.ndarray, size: int) -> np.ndarray:
    """The little-endian unsigned integers of ``size`` bytes at ``pos`` in ``buf``."""
    out = buf[pos].astype(np.uint64)
    for k in range(1, size):
        out |= buf[pos + k].astype(np.uint64) << np.uint64(8 * k)
    return out


class _Parts:
    """The frames found so far, batch by batch."""

    def __init__(self) -> None:
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "id", "ch", "len", "data")}
        self.skipped = {"error frames": 0, "remote frames": 0}
        self._batch: list[tuple] = []  # (positions, times, ids, channels, lengths, payloads) of each frame type

    def add(self, buf: np.ndarray, pos: np.ndarray, kind: np.ndarray, header_size: np.ndarray) -> None:
        """Add the frame objects at ``pos`` (object starts, of types ``kind``) in ``buf``; count the rest."""
        self.skipped["error frames"] += int(np.count_nonzero(kind == CAN_ERROR_EXT))
        fd64 = pos[kind == CAN_FD_MESSAGE_64]
        self._batch = []
        for sel, how in (((kind == CAN_MESSAGE) | (kind == CAN_MESSAGE2), "classic"), (kind == CAN_FD_MESSAGE, "fd")):
            for h in np.unique(header_size[sel]).tolist():
                self._fixed(buf, pos[sel & (header_size == h)], h, how)
        if fd64.size:
            self._frames(buf, fd64, "fd64")
        self._merge()

    def _merge(self) -> None:
        """The batch's frames of every type, back in file order."""
        parts = self._batch
        if not parts:
            return
        if len(parts) == 1:
            self._append(*parts[0][1:])
            return
        order = np.argsort(np.concatenate([p[0] for p in parts]), kind="stable")
        width = max(p[5].shape[1] for p in parts)
        cols = [np.concatenate([p[k] for p in parts])[order] for k in range(1, 5)]
        data = np.concatenate([np.pad(p[5], ((0, 0), (0, width - p[5].shape[1]))) for p in parts])[order]
        self._append(*cols, data)
    def _fixed(self, buf: np.ndarray, pos: np.ndarray, header_size: int, how: str) -> None:
        """Frames of a fixed layout: each object's header and body read as one record."""
        rec = _records(buf, pos, _frame_dtype(header_size, how))
        stamp = rec["stamp"].astype(np.int64)
        t = np.where(rec["time_flags"] == 1, stamp * 10_000, stamp)
        remote = (rec["flags"] & 0x80) != 0
        if how == "classic":
            length = np.minimum(rec["dlc"], 8)
        else:
            length = np.minimum(rec["valid"], _FD_LENGTHS[rec["dlc"] & 15])
        keep = ~remote
        n_remote = int(np.count_nonzero(remote))
        if n_remote:
            self.skipped["remote frames"] += n_remote
            rec, t, length, pos = rec[keep], t[keep], length[keep], pos[keep]
        data = np.ascontiguousarray(rec["data"])
        short = length < data.shape[1]
        if short.any():
            data[np.arange(data.shape[1]) >= length[:, None]] = 0
        self._batch.append((pos, t, rec["id"].astype(np.uint32), rec["ch"].astype(np.int64), length.astype(np.uint8),
                            data))  # fmt: skip

    def _append(self, t, raw_id, ch, length, data) -> None:
        for key, value in (("t", t), ("id", raw_id), ("ch", ch), ("len", length), ("data", data)):
            self.cols[key].append(value)

    def _frames(self, buf: np.ndarray, pos: np.ndarray, how: str) -> None:
        body = pos + _u(buf, pos + 4, 2).astype(np.int64)  # after the object header (v1 or v2)
        stamp = _u(buf, pos + 24, 8).astype(np.int64)
        ten_us = _u(buf, pos + 16, 4) == 1
        t = np.where(ten_us, stamp * 10_000, stamp)
        # CAN_FD_MESSAGE_64: its payload length depends on the optional extended data
        ch, raw_id = buf[body].astype(np.int64), _u(buf, body + 4, 4)
        remote = (_u(buf, body + 12, 4) & np.uint64(0x10)) != 0
        size = _u(buf, pos + 8, 4).astype(np.int64)
        ext_off = buf[body + 35].astype(np.int64)
        room = np.where(ext_off > 0, ext_off, size) - (body - pos) - 40
        length = np.minimum(buf[body + 2].astype(np.int64), np.maximum(room, 0))
        start, width = body + 40, 64
        self.skipped["remote frames"] += int(np.count_nonzero(remote))
        keep = ~remote
        data = buf[start[keep, None] + np.arange(width)]
        length = length[keep]
        data[np.arange(width) >= length[:, None]] = 0
        self._batch.append((pos[keep], t[keep], raw_id[keep].astype(np.uint32), ch[keep], length.astype(np.uint8),
                            data))  # fmt: skip

    def frames(self, origin_ns: int | None) -> Frames:
        c = self.cols
        def cat(k: str, dt) -> np.ndarray:
            return np.concatenate(c[k]) if c[k] else np.empty(0, dt)

        t, raw_id, ch, length = cat("t", np.int64), cat("id", np.uint32), cat("ch", np.int64), cat("len", np.uint8)
        wide = any(d.shape[1] == 64 for d in c["data"])
        blocks = [np.pad(d, ((0, 0), (0, 56))) if wide and d.shape[1] == 8 else d for d in c["data"]]
        data = np.concatenate(blocks) if blocks else np.empty((0, 8), np.uint8)
        names, codes = np.unique(ch, return_inverse=True)
        return Frames(time_ns=t, ids=raw_id & np.uint32(0x1FFFFFFF), extended=(raw_id & np.uint32(0x80000000)) != 0,
                      bus=codes.astype(np.int16), buses=[str(int(n)) for n in names], length=length, data=data,
                      origin_ns=origin_ns, skipped={k: v for k, v in self.skipped.items() if v})  # fmt: skip


def _objects(buf: np.ndarray) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """Starts, types and header sizes of the complete objects in ``buf``; where the first incomplete one starts."""
    n = buf.size
    hits = []
    for o in range(4):
        m = (n - o) // 4
        if m > 0:
            hits.append(np.flatnonzero(buf[o : o + 4 * m].view("<u4") == _LOBJ) * 4 + o)
    cand = np.sort(np.concatenate(hits)) if hits else np.empty(0, np.int64)
    cand = cand[cand + 16 <= n]
    if cand.size == 0:
        if n < 24:
            return cand, 0, cand, cand
        raise ValueError("no object in the decompressed data")
    head = _records(buf, cand, _BASE)
    size = head["size"].astype(np.int64)
    nxt = cand + size + size % 4
    if cand[0] == 0 and np.all(nxt[:-1] == cand[1:]) and np.all(size >= 16):
        whole = nxt <= n
        rest = int(nxt[whole][-1]) if whole.any() else 0
    else:
        starts, rest = _walk(buf, cand, size)
        whole = np.isin(cand, starts)
    return cand[whole], rest, head["type"][whole], head["header_size"][whole]


def _walk(buf: np.ndarray, cand: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, int]:
    """Object by object, as python-can's reader does: the next object starts within 8 bytes of the last one's end."""
    n = buf.size
    starts, ends = cand.tolist(), (cand + size).tolist()
    index = {p: i for i, p in enumerate(starts)}
    out, pos = [], 0
    while True:
        i = next((index[p] for p in range(pos, pos + 8) if p in index), None)
        if i is None:
            if pos + 24 > n:  # an object header cut short by the container: it continues in the next
                return np.asarray(out, dtype=np.int64), pos
            raise ValueError(f"no object at byte {pos} of the decompressed data")
        if ends[i] > n or size[i] < 16:
            return np.asarray(out, dtype=np.int64), starts[i]
        out.append(starts[i])
        pos = ends[i]


def read_blf(path: Path, notes: list[str]) -> Frames:
    """The frames of the BLF file ``path``; a truncated file is read up to the damage, with a note.

    Raises
    ------
    InputFileError
        Not a BLF file, or a container that is corrupt (the message names its byte).
    """
    try:
        with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            try:
                return _read(path, memoryview(mm), notes)
            except InputFileError as exc:
                # the traceback's frames hold views of the map, which then cannot close: raise a copy
                # without it once they are gone
                error = InputFileError(str(exc))
    except ValueError:  # mmap of an empty file
        raise InputFileError(f"{path}: empty file, not a BLF file") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    raise error


def _read(path: Path, mm: memoryview, notes: list[str]) -> Frames:
    size = len(mm)
    if size < _FILE_HEADER.size or bytes(mm[:4]) != MAGIC:
        raise InputFileError(f"{path}: not a BLF file (no LOGG header); empty or corrupt?")
    header = _FILE_HEADER.unpack_from(mm, 0)
    origin_ns = _systemtime_ns(header[14:22])
    pos, parts, pending, tail, damage = header[1], _Parts(), [], b"", None
    while pos < size:
        if pos + _OBJ_BASE.size > size:
            damage = f"an object header at byte {pos} is cut short"
            break
        sig, _, _, obj_size, obj_type = _OBJ_BASE.unpack_from(mm, pos)
        if sig != b"LOBJ" or obj_size < _OBJ_BASE.size:
            raise InputFileError(f"{path}: corrupt BLF file: no valid object at byte {pos} of {size}")
        end = pos + obj_size
        if obj_type == LOG_CONTAINER:
            if pos + _OBJ_BASE.size + _CONTAINER.size > size:
                damage = f"the log container at byte {pos} is cut short in its header"
                break
            method, _ = _CONTAINER.unpack_from(mm, pos + _OBJ_BASE.size)
            body = mm[pos + _OBJ_BASE.size + _CONTAINER.size : min(end, size)]
            try:
                chunk = bytes(body) if method == 0 else zlib.decompressobj().decompress(body)
            except zlib.error as exc:
                raise InputFileError(f"{path}: corrupt BLF file: the log container at byte {pos} "
                                     f"does not decompress ({exc})") from None  # fmt: skip
            pending.append(chunk)
            if end > size:
                damage = f"the log container at byte {pos} ends {end - size} bytes past the end of the file"
        if end > size:
            if damage is None:
                damage = f"the object at byte {pos} ends {end - size} bytes past the end of the file"
            break
        pos = end + obj_size % 4
        if sum(len(c) for c in pending) >= _BATCH:
            tail = _batch(path, parts, tail, pending)
            pending = []
    tail = _batch(path, parts, tail, pending)
    frames = parts.frames(origin_ns)
    if damage is not None:
        last = f", up to {(frames.time_ns[-1] - frames.time_ns[0]) / 1e9:.6g} s" if len(frames) else ""
        notes.append(f"{path}: truncated BLF file ({size} bytes): {damage}; read the {len(frames)} frames "
                     f"before it{last}")  # fmt: skip
    return frames


def _batch(path: Path, parts: _Parts, tail: bytes, pending: list[bytes]) -> bytes:
    """Parse ``tail`` and the decompressed ``pending`` containers; return what continues in the next container."""
    raw = tail + b"".join(pending)
    if not raw:
        return b""
    buf = np.frombuffer(raw, dtype=np.uint8)
    try:
        starts, rest, kind, header_size = _objects(buf)
    except ValueError as exc:
        raise InputFileError(f"{path}: corrupt BLF file: {exc}") from None
    if starts.size:
        parts.add(buf, starts, kind, header_size)
    return raw[rest:]


__all__ = ["MAGIC", "read_blf"]
