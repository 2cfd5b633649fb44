"""ASAM MDF reader (``.mf4``, also MDF 3 ``.mdf``), through asammdf.

Channels are addressed by name; a name that several data groups hold is
written ``Name@G`` with the group index ``G``.  Each data group is one clock
(its master channel, seconds from the start of the recording), so groups
recorded at different rates are aligned by :func:`epslog.align.align`.  The
unit stored with each channel is used for conversion to SI.

Bus-logging channel groups (raw ``CAN_DataFrame`` frames, as CANape,
CANedge and Vector loggers write them; also error, remote, LIN, FlexRay and
Ethernet frames) hold no signals of their own: they are listed as what they
are, and with DBC files (``--dbc``) their CAN data frames are decoded by the
decoder of the CAN traces (:class:`epslog.io.can.DecodedBus`), each message
a clock, its signals ``MESSAGE.SIGNAL``, on the file's time base.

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
from ..errors import ChannelError, DataError, EpslogError, InputFileError
from .source import Signal, Source, missing

if TYPE_CHECKING:
    from .described import GroupInfo
    from .options import ReadOptions

MDF_MAGIC = b"MDF     "
_MAX_BLOCKS = 2_000_000
#: The structure channels of the bus-logging channel groups (ASAM MDF bus logging), by what they log.
BUS_FRAMES = {
    "CAN_DataFrame": "CAN", "CAN_ErrorFrame": "CAN error", "CAN_RemoteFrame": "CAN remote",
    "LIN_Frame": "LIN", "FLX_Frame": "FlexRay", "ETH_Frame": "Ethernet",
}  # fmt: skip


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

    def __init__(self, path: Path, options: ReadOptions | None = None, *, notes: list[str] | None = None):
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
                # asammdf would scan every bus-logging frame on opening: the CAN decoder reads them instead
                self.mdf = MDF(path, process_bus_logging=False)
            except Exception as exc:  # asammdf raises anything from ValueError to its own MdfException
                error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if error is not None:
            raise InputFileError(f"{path}: not a readable MDF file (truncated or corrupt?): {error}")
        self.version = version
        self.bus_groups = self._bus_groups()
        masters = self.mdf.masters_db
        self._where: dict[str, list[tuple[int, int]]] = {}
        for name, places in self.mdf.channels_db.items():
            places = [(g, i) for g, i in places if masters.get(g) != i and g not in self.bus_groups]
            if places:
                self._where[name] = places
        self._clocks: dict[int, Clock] = {}
        self.bus = None
        self._bus_options = options
        self._notes = notes if notes is not None else []
        if options is not None:
            self._open_bus(options)

    def _bus_groups(self) -> dict[int, str]:
        """The bus-logging channel groups: group index to what they log (``"CAN"``, ``"LIN"``, ...)."""
        out = {}
        for g, grp in enumerate(self.mdf.groups):
            names = {ch.name for ch in grp.channels}
            kind = next((k for n, k in BUS_FRAMES.items() if n in names), None)
            if kind is not None:
                out[g] = kind
        return out

    def _can_groups(self) -> list[int]:
        return [g for g, kind in self.bus_groups.items() if kind == "CAN"]

    def _open_bus(self, options: ReadOptions) -> None:
        """Decode the CAN bus logging with the DBC files of ``options``, if it gives any."""
        from .can import DecodedBus, dbc_files, load_dbc

        dbcs = dbc_files(options)
        if not dbcs and options.can_channel is None:
            return
        if not self._can_groups():
            what = "a DBC" if dbcs else "a CAN channel"
            raise EpslogError(f"{self.path}: {what} applies to CAN bus logging, and the MDF file has none")
        if not dbcs:
            raise _needs_dbc(self.path)
        dbc = load_dbc(dbcs)
        frames = self.can_frames()
        self.bus = DecodedBus(frames, dbc, path=self.path, can_channel=options.can_channel, notes=self._notes,
                              relative=False)  # fmt: skip

    def can_frames(self):
        """The data frames of every CAN bus-logging group, in time order (:class:`epslog.io.can.frames.Frames`)."""
        from .can.frames import Frames, bus_codes, payloads

        parts = []
        for g in self._can_groups():
            error = None
            with _quiet_finalizers():
                try:
                    sig = self.mdf.get("CAN_DataFrame", group=g)
                except Exception as exc:  # noqa: BLE001  (corrupt data blocks surface here)
                    error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if error is not None:
                raise InputFileError(f"{self.path}: cannot read the CAN bus logging of data group {g}: {error}")
            parts.append((sig.samples, np.asarray(sig.timestamps, dtype=np.float64)))
        try:
            rec = np.concatenate([p[0] for p in parts]) if len(parts) > 1 else parts[0][0]
        except (TypeError, ValueError):  # numpy's words for records of different fields
            raise InputFileError(f"{self.path}: the CAN bus logging groups have different fields; corrupt?") from None
        t = np.concatenate([p[1] for p in parts]) if len(parts) > 1 else parts[0][1]
        def field(name: str) -> np.ndarray:
            return rec[f"CAN_DataFrame.{name}"]

        names = rec.dtype.names or ()
        need = ["DataBytes", "ID"]
        if "CAN_DataFrame.DataBytes" in names and rec["CAN_DataFrame.DataBytes"].dtype != object:
            need.append("DataLength" if "CAN_DataFrame.DataLength" in names else "DLC")
        for n in need:
            if f"CAN_DataFrame.{n}" not in names:
                raise InputFileError(f"{self.path}: the CAN bus logging has no field CAN_DataFrame.{n}; corrupt?")
        raw = field("DataBytes")
        if raw.dtype == object:  # variable-length payloads (VLSD)
            data, length = payloads([bytes(b) for b in raw])
        else:
            data = np.ascontiguousarray(raw, dtype=np.uint8).reshape(len(rec), -1)
            length = np.asarray(field("DataLength") if "CAN_DataFrame.DataLength" in names else field("DLC"),
                                dtype=np.uint8)  # fmt: skip
            data = np.where(np.arange(data.shape[1]) < length[:, None], data, 0).astype(np.uint8)
        ids = np.asarray(field("ID"), dtype=np.uint32)
        ext = (np.asarray(field("IDE"), dtype=bool) if "CAN_DataFrame.IDE" in names
               else (ids & np.uint32(0x80000000)) != 0)  # fmt: skip
        bus, buses = bus_codes(np.asarray(field("BusChannel")).tolist() if "CAN_DataFrame.BusChannel" in names
                               else [1] * len(rec))  # fmt: skip
        start = getattr(self.mdf.header, "start_time", None)
        origin = round(start.timestamp() * 1e6) * 1000 if start is not None else None
        order = np.argsort(t, kind="stable") if len(parts) > 1 else slice(None)
        return Frames(time_ns=np.round(t * 1e9).astype(np.int64)[order], ids=(ids & np.uint32(0x1FFFFFFF))[order],
                      extended=ext[order], bus=bus[order], buses=buses, length=length[order], data=data[order],
                      origin_ns=origin)  # fmt: skip

    def names(self) -> list[str]:
        return self._channel_names() + (self.bus.names() if self.bus is not None else [])

    def _channel_names(self) -> list[str]:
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
            raise missing(self.path, "channel", name, self.names(), context)  # the decoded signals too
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
        on_bus = [n for n in names if self._base(n) not in self._where and (self.bus is not None or self._can_groups())]
        if on_bus and self.bus is None:
            if any("." in n for n in on_bus):
                raise _needs_dbc(self.path)
            on_bus = []  # a plain name that is no channel: the missing channel's message below
        decoded = dict(zip(on_bus, self.bus.signals(on_bus, context=context))) if on_bus else {}
        plain = self._channel_signals([n for n in names if n not in decoded], context)
        return [decoded[n] if n in decoded else plain.pop(0) for n in names]

    def _channel_signals(self, names: Sequence[str], context: dict[str, str] | None) -> list[Signal]:
        if not names:
            return []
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
        for name in self._channel_names():
            g, i = self._resolve(name)
            ch = self.mdf.groups[g].channels[i]
            unit = getattr(ch, "unit", "") or ""
            if unit:
                out[name] = unit
        return out

    def time_channel(self) -> tuple[str, str | None]:
        return "each data group's master channel", "s"

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from .described import FieldInfo, GroupInfo, clock_info

        units = self.units()
        by_group: dict[int, list[str]] = {}
        for name in self._channel_names():
            by_group.setdefault(self.group_of(name), []).append(name)
        groups = []
        for g, members in sorted(by_group.items()):
            sig = self._channel_signals(members[:1], None)[0]
            comment = getattr(self.mdf.groups[g].channel_group, "comment", "") or ""
            fields = [FieldInfo(name=n, unit=units.get(n), type="number", numeric=True) for n in members]
            groups.append(GroupInfo(name=str(g), kind="data group", description=comment,
                                    clock=clock_info(sig.clock, gap_factor=gap_factor), fields=fields))  # fmt: skip
        return groups + self._bus_infos(gap_factor)

    def _bus_infos(self, gap_factor: float) -> list[GroupInfo]:
        """The bus-logging groups as what they are; with a DBC, the messages decoded from them."""
        from .described import ClockInfo, GroupInfo

        out = []
        for g, kind in sorted(self.bus_groups.items()):
            grp = self.mdf.groups[g]
            frames = int(grp.channel_group.cycles_nr)
            desc = f"raw {kind} bus logging, {_count(frames)} frames"
            clock = None
            if kind == "CAN":
                buses = self._buses(g)
                many = "es" if len(buses) != 1 else ""
                desc = f"raw CAN bus logging, {len(buses)} bus{many}, {_count(frames)} frames"
                desc += ": decoded with the DBC" if self.bus is not None else ": decode with --dbc"
            with _quiet_finalizers():
                try:
                    master = self.mdf.get_master(g)
                except Exception:  # noqa: BLE001  (an unreadable master: the frame count says enough)
                    master = None
            if master is not None and len(master):
                # frames of many IDs share time stamps: the mean frame rate, not a sample clock's problems
                t0, t1 = float(master[0]), float(master[-1])
                clock = ClockInfo(label=f"data group {g} (time)", samples=len(master), start=t0, end=t1,
                                  rate_hz=(len(master) - 1) / (t1 - t0) if t1 > t0 else None)  # fmt: skip
            out.append(GroupInfo(name=str(g), kind="bus logging", description=desc, clock=clock, fields=[]))
        return out + (self.bus.groups(gap_factor) if self.bus is not None else [])

    def _buses(self, group: int) -> list[str]:
        with _quiet_finalizers():
            try:
                ch = self.mdf.get("CAN_DataFrame.BusChannel", group=group, samples_only=True)[0]
            except Exception:  # noqa: BLE001  (no BusChannel field: one bus)
                return ["1"]
        return [str(int(b)) for b in np.unique(ch)]

    def details(self) -> dict:
        start = getattr(self.mdf.header, "start_time", None)
        d = {
            "version": self.version,
            "data_groups": len(self.mdf.groups),
            "start_time": start.isoformat() if start is not None else None,
        }
        if self.bus_groups:
            d["bus_logging"] = {str(g): {"kind": kind, "frames": int(self.mdf.groups[g].channel_group.cycles_nr)}
                                for g, kind in sorted(self.bus_groups.items())}  # fmt: skip
        if self.bus is not None:
            d["can"] = self.bus.details(None)
        return d

    def close(self) -> None:
        self.mdf.close()


def _needs_dbc(path: Path) -> EpslogError:
    from .can import needs_dbc

    return needs_dbc(path, "the MDF file's CAN bus logging")


def _count(n: int) -> str:
    """``11 M``, ``9604``: a frame count for a line of text."""
    return f"{n / 1e6:.3g} M" if n >= 1_000_000 else str(n)


def open_mdf(path: Path, options: ReadOptions, *, notes: list[str]) -> MdfSource:
    """The :class:`MdfSource` of ``path`` (its format entry's opener)."""
    return MdfSource(path, options, notes=notes)


def describe_mdf(details: dict) -> str:
    """``MDF 4.10, 2 data groups, starts ...``, from the source's details."""
    from .can.bus import describe_frames

    start = f", starts {details['start_time']}" if details.get("start_time") else ""
    bus = details.get("bus_logging", {})
    logging = ""
    if bus:
        frames = sum(b["frames"] for b in bus.values())
        kinds = ", ".join(dict.fromkeys(b["kind"] for b in bus.values()))
        logging = f", {kinds} bus logging ({_count(frames)} frames)"
        if details.get("can"):
            logging += f": {describe_frames(details['can'])}"
    return f"MDF {details.get('version')}, {details.get('data_groups')} data groups{logging}{start}"
