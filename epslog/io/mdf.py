"""ASAM MDF reader (``.mf4``, also MDF 3 ``.mdf``), through asammdf.

Channels are addressed by name; a name that several data groups hold is
written ``Name@G`` with the group index ``G``.  Each data group is one clock
(its master channel, seconds from the start of the recording), so groups
recorded at different rates are aligned by :func:`epslog.align.align`.  The
unit stored with each channel is used for conversion to SI.

Before asammdf sees an MDF 4 file, its block structure is checked (every
linked block must lie inside the file), so that a truncated or corrupt file
is reported as such rather than as an error deep inside the library.
"""

from __future__ import annotations

import contextlib
import gc
import mmap
import struct
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..align.series import Clock
from ..errors import ChannelError, DataError, InputFileError
from .source import Signal, Source, missing

if TYPE_CHECKING:
    from .info import GroupInfo
    from .options import ReadOptions

MDF_MAGIC = b"MDF     "
_MAX_BLOCKS = 2_000_000


def check_mdf4_blocks(path: Path, data: bytes | memoryview) -> None:
    """Raise :class:`InputFileError` unless every block reachable from the MDF 4 header lies in the file."""
    size = len(data)
    if size < 64 + 24:
        raise InputFileError(f"{path}: truncated MDF file ({size} bytes, not even a header)")
    seen: set[int] = set()
    stack = [64]
    while stack:
        at = stack.pop()
        if at in seen:
            continue
        seen.add(at)
        if len(seen) > _MAX_BLOCKS:
            break
        if at + 24 > size:
            raise InputFileError(
                f"{path}: truncated or corrupt MDF file: a block at byte {at} lies past its end ({size} bytes)"
            )
        ident = data[at : at + 4]
        length, n_links = struct.unpack_from("<QQ", data, at + 8)
        if not ident.startswith(b"##") or length < 24 + 8 * n_links:
            raise InputFileError(f"{path}: corrupt MDF file: no valid block at byte {at}")
        if at + length > size:
            raise InputFileError(
                f"{path}: truncated MDF file: the {ident[2:].decode('ascii', 'replace')} block at byte {at} "
                f"needs {length} bytes, the file ends {size - at} bytes after its start"
            )
        links = struct.unpack_from(f"<{n_links}Q", data, at + 24)
        stack.extend(link for link in links if link)


@contextlib.contextmanager
def _quiet_finalizers():
    """Keep asammdf's objects that failed half-way through construction from printing on collection."""
    old = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook = old


class MdfSource(Source):
    """An MDF file opened with asammdf (see the module docstring)."""

    format = "mdf"

    def __init__(self, path: Path):
        self.path = path
        try:
            with open(path, "rb") as fh:
                head = fh.read(64)
                if not head.startswith(MDF_MAGIC):
                    raise InputFileError(f"{path}: not an MDF file (no 'MDF' identification block)")
                version = head[8:16].decode("ascii", "replace").strip()
                if version.startswith("4"):
                    with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                        check_mdf4_blocks(path, data)
        except OSError as exc:
            raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        from asammdf import MDF

        error = None
        with _quiet_finalizers():
            try:
                self.mdf = MDF(path)
            except Exception as exc:  # asammdf raises anything from ValueError to its own MdfException
                error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if error is not None:
            raise InputFileError(f"{path}: not a readable MDF file (truncated or corrupt?): {error}")
        self.version = version
        masters = self.mdf.masters_db
        self._where: dict[str, list[tuple[int, int]]] = {}
        for name, places in self.mdf.channels_db.items():
            places = [(g, i) for g, i in places if masters.get(g) != i]
            if places:
                self._where[name] = places
        self._clocks: dict[int, Clock] = {}

    def names(self) -> list[str]:
        out = []
        for name, places in self._where.items():
            if len(places) == 1:
                out.append(name)
            else:
                out.extend(f"{name}@{g}" for g, _ in places)
        return out

    def group_of(self, name: str) -> int:
        """The data group that holds channel ``name`` (after :meth:`resolve`)."""
        return self._resolve(name)[0]

    def _resolve(self, name: str, context: dict[str, str] | None = None) -> tuple[int, int]:
        base, group = name, None
        if "@" in name:
            head, _, tail = name.rpartition("@")
            if tail.isdigit() and head in self._where:
                base, group = head, int(tail)
        places = self._where.get(base)
        if places is None:
            raise missing(self.path, "channel", name, self.names(), context)
        if group is not None:
            for g, i in places:
                if g == group:
                    return g, i
            groups = ", ".join(str(g) for g, _ in places)
            raise ChannelError(f"{self.path}: channel '{base}' is not in data group {group} (it is in {groups})")
        if len(places) > 1:
            options = " or ".join(f"'{base}@{g}'" for g, _ in places)
            raise ChannelError(f"{self.path}: channel '{base}' is in {len(places)} data groups; write {options}")
        return places[0]

    def _clock(self, group: int, timestamps: np.ndarray) -> Clock:
        clock = self._clocks.get(group)
        if clock is None:
            clock = Clock(
                time=np.ascontiguousarray(timestamps, dtype=np.float64),
                label=f"data group {group} (time)",
                where=lambda i, g=group: f"sample {i + 1} of data group {g}",
            )
            self._clocks[group] = clock
        return clock

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        places = [self._resolve(name, context) for name in names]
        error = None
        with _quiet_finalizers():
            try:
                got = self.mdf.select([(self._base(n), g, i) for n, (g, i) in zip(names, places)])
            except Exception as exc:  # corrupt data blocks surface here
                error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if error is not None:
            raise InputFileError(f"{self.path}: cannot read the channels (truncated or corrupt file?): {error}")
        out = []
        for name, (g, _), sig in zip(names, places, got):
            samples = np.asarray(sig.samples)
            if samples.dtype.kind not in "fiub" or samples.ndim != 1:
                raise DataError(f"{self.path}: channel '{name}' holds {samples.dtype} values, not numbers")
            if sig.timestamps.shape != samples.shape:
                raise DataError(f"{self.path}: data group {g} has no time channel for '{name}'")
            label = f"channel '{name}' (data group {g})"
            clock = self._clock(g, sig.timestamps)
            out.append(Signal(name, samples.astype(np.float64), clock, sig.unit or None, label))
        return out

    def _base(self, name: str) -> str:
        head, _, tail = name.rpartition("@")
        return head if tail.isdigit() and head in self._where else name

    def units(self) -> dict[str, str]:
        """The unit each channel states (without reading its samples)."""
        out = {}
        for name in self.names():
            g, i = self._resolve(name)
            ch = self.mdf.groups[g].channels[i]
            unit = getattr(ch, "unit", "") or ""
            if unit:
                out[name] = unit
        return out

    def time_channel(self) -> tuple[str, str | None]:
        return "each data group's master channel", "s"

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from .info import FieldInfo, GroupInfo, clock_info

        units = self.units()
        by_group: dict[int, list[str]] = {}
        for name in self.names():
            by_group.setdefault(self.group_of(name), []).append(name)
        groups = []
        for g, members in sorted(by_group.items()):
            sig = self.signals(members[:1])[0]
            comment = getattr(self.mdf.groups[g].channel_group, "comment", "") or ""
            fields = [FieldInfo(name=n, unit=units.get(n), type="number", numeric=True) for n in members]
            groups.append(GroupInfo(name=str(g), kind="data group", description=comment,
                                    clock=clock_info(sig.clock, gap_factor=gap_factor), fields=fields))  # fmt: skip
        return groups

    def details(self) -> dict:
        start = getattr(self.mdf.header, "start_time", None)
        return {
            "version": self.version,
            "data_groups": len(self.mdf.groups),
            "start_time": start.isoformat() if start is not None else None,
        }

    def close(self) -> None:
        self.mdf.close()


def open_mdf(path: Path, options: ReadOptions, *, notes: list[str]) -> MdfSource:
    """The :class:`MdfSource` of ``path`` (its format entry's opener)."""
    return MdfSource(path)


def describe_mdf(details: dict) -> str:
    """``MDF 4.10, 2 data groups, starts ...``, from the source's details."""
    start = f", starts {details['start_time']}" if details.get("start_time") else ""
    return f"MDF {details.get('version')}, {details.get('data_groups')} data groups{start}"
