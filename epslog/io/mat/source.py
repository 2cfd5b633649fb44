"""The source of a MAT file: its version found from its header, its variables read, its signals named."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ...align.series import Clock
from ...errors import ChannelError, DataError, InputFileError, did_you_mean
from ...units import to_si, unit_for_channel
from ..source import Signal, Source, missing
from .catalogue import Catalogue, Entry, object_message
from .hdf5 import HDF5_SIGNATURE

if TYPE_CHECKING:
    from ..described import GroupInfo
    from ..mapping import ChannelSource
    from ..options import ReadOptions

#: What a MAT file's first bytes say of its version: the text header of v5 (and v6, v7) and v7.3.
MATLAB_HEADER = b"MATLAB"
def sniff(path: Path) -> tuple[str, str | None]:
    """The MAT version of ``path`` (``"7.3"``, ``"5"`` or ``"4"``, the one without a header) and its header text.

    Raises
    ------
    InputFileError
        An HDF5 file that is not a MAT file, a header cut short.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(520)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    text = _header_text(head)
    if head[512:520] == HDF5_SIGNATURE:
        if head.startswith(MATLAB_HEADER):
            return "7.3", text
        raise InputFileError(f"{path}: an HDF5 file, not a MAT file: its 512-byte user block holds no 'MATLAB 7.3 "
                             "MAT-file' header")  # fmt: skip
    if head.startswith(HDF5_SIGNATURE):
        raise InputFileError(f"{path}: an HDF5 file, not a MAT file (MATLAB 7.3 writes its 'MATLAB 7.3 MAT-file' "
                             "header first and the HDF5 data after 512 bytes); save the variables from MATLAB with "
                             "save -v7.3, or as a MAT file of an earlier version")  # fmt: skip
    if head.startswith(b"MATLAB 7.3"):
        raise InputFileError(f"{path}: cut short or corrupt MAT 7.3 file: no HDF5 data after its 512-byte header")
    if head.startswith(MATLAB_HEADER):
        if len(head) < 128:
            raise InputFileError(f"{path}: cut short MAT file ({len(head)} bytes, not even its 128-byte header)")
        return "5", text
    return "4", None


def _header_text(head: bytes) -> str:
    raw = head[:116].split(b"\x00", 1)[0].decode("ascii", "replace")
    return "".join(c if c.isprintable() else "?" for c in raw).strip()


class MatSource(Source):
    """A MATLAB MAT file of version 4, 5 (6, 7) or 7.3 (see :mod:`epslog.io.mat`)."""

    format = "mat"

    def __init__(self, path: Path, options: ReadOptions | None = None, *, notes: list[str] | None = None):
        self.path = Path(path)
        self.notes = notes if notes is not None else []
        self._h5 = None
        self.version, self.header = sniff(self.path)
        cmap = options.mapping if options is not None else None
        self._time_entry: ChannelSource | None = cmap.get("time") if cmap is not None else None
        self._map_path = cmap.path if cmap is not None else None
        self._clocks: dict[str, Clock] = {}
        try:
            variables = self._read_variables()
            self.catalogue = Catalogue(variables, time_source=self._time_entry.source if self._time_entry else None)
            self._check_opened(variables)
        except BaseException:
            self.close()
            raise

    def _read_variables(self):
        if self.version == "7.3":
            from .hdf5 import Hdf5Mat

            self._h5 = Hdf5Mat(self.path)
            return self._h5.variables()
        from .v5 import read_v5

        return read_v5(self.path, self.notes, headed=self.version == "5")

    def _check_opened(self, variables: dict) -> None:
        cat = self.catalogue
        if not variables:
            raise InputFileError(f"{self.path}: a MAT file without variables")
        if not cat.entries and cat.objects:
            var, mclass = next(iter(cat.objects.items()))
            raise InputFileError(object_message(self.path, var, mclass))
        entry = self._time_entry
        if entry is not None and cat.times[entry.source].vector is None:
            vectors = [e.name for e in cat.entries.values()] + [k for k, tv in cat.times.items() if tv.vector is not None]
            raise ChannelError(f"{self.path}: no time vector '{entry.source}' (the source of 'time' in "
                               f"{self._map_path}){did_you_mean(entry.source, vectors)}")  # fmt: skip

    # --- signals --------------------------------------------------------------------------------

    def names(self) -> list[str]:
        return self.catalogue.names()

    def lookup(self, channel: str) -> str | None:
        cat = self.catalogue
        if channel in cat.ambiguous:
            raise cat.ambiguity(channel, path=self.path)
        entry = cat.entry(channel)
        return channel if entry is not None and not entry.is_time else None

    def _resolve(self, name: str, context: dict[str, str] | None) -> Entry:
        cat = self.catalogue
        entry = cat.entry(name)
        if entry is not None:
            return entry
        if name in cat.ambiguous:
            raise cat.ambiguity(name, path=self.path)
        held = cat.object_of(name)
        if held is not None:
            raise ChannelError(object_message(self.path, *held))
        error = missing(self.path, "signal", name, self.names(), context)
        if cat.objects:
            held = ", ".join(f"'{v}' ({c})" for v, c in cat.objects.items())
            error = ChannelError(f"{error} (the MATLAB objects {held} are not decoded)")
        raise error

    def clock(self, key: str) -> Clock:
        """The clock of the time vector ``key``, in seconds."""
        clock = self._clocks.get(key)
        if clock is not None:
            return clock
        tv = self.catalogue.times[key]
        if tv.vector is None:
            raise DataError(f"{self.path}: no time for the signals of '{key}': {tv.why}")
        raw = tv.vector.values()
        where = f"{self.path}, time vector '{key}'"
        entry = self._time_entry
        if entry is not None and entry.source == key:
            unit = unit_for_channel(entry.unit or "s", "time", where=where)
            seconds = to_si(raw, unit, scale=entry.scale, offset=entry.offset)
        else:
            seconds = to_si(raw, unit_for_channel(tv.unit or "s", "time", where=where))
        clock = Clock(time=seconds, label=f"time vector '{key}'", where=lambda i, k=key: f"sample {i + 1} of '{k}'")
        self._clocks[key] = clock
        return clock

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        out = []
        for name in names:
            entry = self._resolve(name, context)
            why = self.catalogue.times[entry.time].why
            if self.catalogue.times[entry.time].vector is None:
                raise DataError(f"{self.path}: {entry.label} has no time: {why}")
            clock = self.clock(entry.time)
            self.catalogue.check_length(entry, clock.time.size, where=str(self.path))
            out.append(Signal(name, entry.vector.values(), clock, entry.unit, entry.label))
        return out

    def time_channel(self) -> tuple[str, str | None]:
        entry = self._time_entry
        if entry is not None:
            return f"time vector '{entry.source}' (the mapping's time)", entry.unit or "s"
        used = [k for k, tv in self.catalogue.times.items() if tv.vector is not None]
        if not used:
            return "no time vector (t, time or Time, or the map's time entry)", None
        if len(used) == 1:
            return f"time vector '{used[0]}'", self.catalogue.times[used[0]].unit or "s"
        listed = ", ".join(f"'{k}'" for k in used[:4]) + (", ..." if len(used) > 4 else "")
        return f"each signal's time vector ({listed})", "s"

    # --- what the file holds ------------------------------------------------------------------

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from .info import describe_groups

        return describe_groups(self.catalogue, self.clock, path=self.path, gap_factor=gap_factor)

    def details(self) -> dict:
        cat = self.catalogue
        d: dict = {"version": self.version, "variables": len(cat.variables)}
        if self.header:
            d["header"] = self.header
        if cat.layouts:
            d["layouts"] = list(cat.layouts)
        if cat.objects:
            d["objects"] = dict(cat.objects)
        d["time_vectors"] = [k for k, tv in cat.times.items() if tv.vector is not None]
        return d

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()


def open_mat(path: Path, options: ReadOptions, *, notes: list[str]) -> MatSource:
    """The :class:`MatSource` of ``path`` (its format entry's opener)."""
    return MatSource(path, options, notes=notes)


_TITLE = re.compile(r"MATLAB [0-9.]+ MAT-file")
_CREATED = re.compile(r"Created on:\s*(.*?)\s*(?:HDF5 schema.*)?$")


def describe_mat(details: dict) -> str:
    """``MATLAB 5.0 MAT-file, 3 variables: Simulink structure with time 'eps_log', created ...``."""
    version = details.get("version")
    said = _TITLE.match(details.get("header") or "")
    head = said.group(0) if said else f"MATLAB {version} MAT-file" if version != "4" else "MATLAB 4 MAT-file (no header)"
    count = details.get("variables", 0)
    out = f"{head}, {count} variable{'s' if count != 1 else ''}"
    if details.get("layouts"):
        out += ": " + ", ".join(details["layouts"])
    if details.get("objects"):
        out += "; undecoded objects: " + ", ".join(f"{v} ({c})" for v, c in details["objects"].items())
    created = _CREATED.search(details.get("header") or "")
    return out + (f", created {created.group(1)}" if created and created.group(1) else "")
