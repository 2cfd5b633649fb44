"""The signals of a MAT file's variables: their names, their time vectors, their units.

The naming rules (see :mod:`epslog.io.mat`) are applied here to the
:mod:`.tree` of the file's variables, whichever version it is:

- a numeric vector (row or column) is a signal named by its path: ``VAR``,
  ``VAR.FIELD``, ``VAR.A.B``, ``VAR(i).FIELD`` in a struct array; a matrix
  gives one signal per column, ``VAR(:,j)``, or per row, ``VAR(i,:)``,
  whichever of its dimensions is the longer (the samples);
- such a signal is timed by the mapping's ``time`` entry, else by the
  nearest vector named ``t``, ``time`` or ``Time`` of as many samples: in
  its own struct, then in each struct above it, then at the top level;
- a Simulink structure with time (``VAR.time``, ``VAR.signals(i).values``)
  names each signal ``VAR.LABEL`` (``VAR.LABEL(j)`` for the columns of a
  multi-column signal), also ``LABEL`` alone where no other signal of the
  file claims it, and always ``VAR.signals(i).values`` (``...values(:,j)``);
- a dSPACE recording (``REC.X(j)`` rasters, ``REC.Y(i)`` signals) names each
  signal by its full ``Name``, by the last component of that path where
  unique, and always ``REC.Y(i)``; it is timed by the raster its
  ``XIndex`` (else its ``Raster``) names and has the unit of its ``Unit``.

Each time vector is one :class:`~epslog.align.Clock`; signals on different
ones are aligned as MF4 data groups are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import ChannelError, DataError
from .tree import Node, Numeric, Opaque, Struct, text_of

#: The names a time vector of plain variables goes by, in the order they are preferred.
TIME_NAMES = ("t", "time", "Time")
#: The deepest struct nesting named.
MAX_DEPTH = 64
#: How the user exports what epslog cannot decode, by the object's class (the fallback: any other class).
EXPORT_HINTS = {
    "Simulink.SimulationData.Dataset": "take each element's timeseries (ts = ds{1}.Values) and save its time and "
                                       "values as arrays (t = ts.Time; x = ts.Data; save('f.mat', 't', 'x', '-v7'))",
    "": "save its time and values as arrays (t = ts.Time; x = ts.Data; save('f.mat', 't', 'x', '-v7'))",
}  # fmt: skip
_LOG_AS = "or log the signals in the 'Structure With Time' format"


def object_hint(mclass: str) -> str:
    """What a MATLAB object of class ``mclass`` is to epslog, and how to export it instead."""
    hint = EXPORT_HINTS.get(mclass, EXPORT_HINTS[""])
    return f"a MATLAB {mclass} object, which no Python reader decodes; in MATLAB, {hint} {_LOG_AS}"


def object_message(path: Path, var: str, mclass: str) -> str:
    """The one line for a MATLAB object epslog cannot read, with how to export it instead."""
    return f"{path}: variable '{var}' is {object_hint(mclass)}"

_SIMULINK = "structure with time"
_DSPACE = "raster"


@dataclass(eq=False)
class Vector:
    """A vector of the file: a numeric vector, or one column (``axis=1``) or row (``axis=0``) of a matrix."""

    node: Numeric
    axis: int | None = None
    index: int = 0

    def __len__(self) -> int:
        if self.axis is None:
            return max(self.node.shape)
        return self.node.shape[0] if self.axis == 1 else self.node.shape[1]

    def describe(self) -> str:
        """``1x3001 double``, ``column 2 of 3001x2 double``."""
        if self.axis is None:
            return self.node.describe()
        return f"{'column' if self.axis == 1 else 'row'} {self.index + 1} of {self.node.describe()}"

    def values(self) -> np.ndarray:
        """Its values as float64, shape (n,)."""
        arr = self.node.values()
        if self.axis is None:
            arr = arr.reshape(-1)
        else:
            arr = arr[:, self.index] if self.axis == 1 else arr[self.index, :]
        return np.array(arr, dtype=np.float64)


@dataclass(eq=False)
class TimeVector:
    """One clock of the file: its key (how it is named), its vector (``None``: missing, ``why``) and unit."""

    key: str
    vector: Vector | None
    unit: str | None = None
    why: str = ""


@dataclass(eq=False)
class Entry:
    """One signal: its primary name, the vector it reads, its time vector (by key), unit and group."""

    name: str
    vector: Vector
    label: str
    time: str | None = None
    unit: str | None = None
    group: str = ""
    scopes: tuple[str, ...] = ()  # plain signals: the structs above it, nearest first ("" the top level)
    aliases: list[str] = field(default_factory=list)
    is_time: bool = False


@dataclass(eq=False)
class Group:
    """Signals on one time vector, for ``epslog info``: ``kind``, ``name`` and ``description``."""

    kind: str
    name: str
    description: str
    time: str | None


class Catalogue:
    """Every signal of a file's variables, by name (see the module docstring).

    Parameters
    ----------
    variables : dict of str to node
        The file's variables, in its order.
    time_source : str or None
        The mapping's ``time`` entry (a vector's name), for the plain signals.
    """

    def __init__(self, variables: dict[str, Node], *, time_source: str | None = None):
        self.entries: dict[str, Entry] = {}
        self.times: dict[str, TimeVector] = {}
        self.groups: dict[str, Group] = {}
        self.objects: dict[str, str] = {}
        self.others: list[tuple[str, str]] = []
        self.layouts: list[str] = []
        self.aliases: dict[str, str] = {}
        self.ambiguous: dict[str, list[str]] = {}
        self._claims: dict[str, list[str]] = {}
        self.time_source = time_source
        self.variables = list(variables)
        for name, node in variables.items():
            self._add(name, node, ("",), 0)
        self._time_plain()
        self._settle_aliases()

    # --- walking the variables ---------------------------------------------------------------

    def _add(self, path: str, node: Node, scopes: tuple[str, ...], depth: int) -> None:
        if isinstance(node, Opaque):
            self.objects[path] = node.mclass
        elif isinstance(node, Struct) and depth < MAX_DEPTH:
            if _is_simulink(node):
                self._simulink(path, node)
            elif _is_dspace(node):
                self._dspace(path, node)
            elif len(node.elements) == 1:
                for key, child in node.elements[0].items():
                    self._add(f"{path}.{key}", child, (path, *scopes), depth + 1)
            else:
                for k, element in enumerate(node.elements):
                    for key, child in element.items():
                        self._add(f"{path}({k + 1}).{key}", child, (f"{path}({k + 1})", path, *scopes), depth + 1)
        elif isinstance(node, Numeric) and node.is_vector():
            self._plain(Entry(path, Vector(node), f"variable '{path}'", scopes=scopes))
        elif isinstance(node, Numeric) and node.is_matrix():
            rows, cols = node.shape
            axis = 1 if rows >= cols else 0
            for j in range(cols if axis == 1 else rows):
                name = f"{path}(:,{j + 1})" if axis == 1 else f"{path}({j + 1},:)"
                self._plain(Entry(name, Vector(node, axis, j), f"'{name}' of matrix '{path}'", scopes=scopes))
        else:
            self.others.append((path, node.describe()))

    def _plain(self, entry: Entry) -> None:
        self.entries[entry.name] = entry

    def _signal(self, entry: Entry, *, own: tuple[str, ...] = (), claims: tuple[str, ...] = ()) -> None:
        """A signal of a Simulink or dSPACE layout: ``own``, names only it has (its path in the structs);
        ``claims``, names it goes by where no other signal claims them."""
        if entry.name in self.entries:
            return
        self.entries[entry.name] = entry
        for alias in own:
            if alias != entry.name:
                self.aliases[alias] = entry.name
                entry.aliases.append(alias)
        for alias in claims:
            self._claims.setdefault(alias, []).append(entry.name)

    def _simulink(self, path: str, node: Struct) -> None:
        """A Simulink structure with time: ``path.time`` and the elements of ``path.signals``."""
        fields = node.elements[0]
        key = f"{path}.time"
        time = fields["time"]
        if isinstance(time, Numeric) and time.size >= 1 and not time.complex and min(time.shape) <= 1:
            self.times[key] = TimeVector(key, Vector(time))
            n = time.size
        else:
            why = f"'{key}' is empty: the structure was saved without time; log it as 'Structure With Time'"
            self.times[key] = TimeVector(key, None, why=why)
            n = None
        block = text_of(fields.get("blockName"))
        self.groups[key] = Group(_SIMULINK, path, f"Simulink, block '{block}'" if block else "Simulink", key)
        self.layouts.append(f"Simulink structure with time '{path}'")
        signals = fields["signals"]
        labels = [text_of(el.get("label")) or "" for el in signals.elements]
        for i, el in enumerate(signals.elements):
            values = el.get("values")
            base = f"{path}.signals({i + 1}).values"
            if not isinstance(values, Numeric) or values.complex or len(values.shape) != 2 or values.size == 0:
                self.others.append((base, values.describe() if values is not None else "missing"))
                continue
            label = labels[i] if labels[i] and labels.count(labels[i]) == 1 else ""
            rows, cols = values.shape
            axis = 0 if n is not None and rows != n and cols == n else 1
            count = cols if axis == 1 else rows
            for j in range(count):
                own = f"({j + 1})" if count > 1 else ""
                pick = (f"(:,{j + 1})" if axis == 1 else f"({j + 1},:)") if count > 1 else ""
                vector = Vector(values, axis if count > 1 else None, j)
                name = f"{path}.{label}{own}" if label else base + pick
                entry = Entry(name, vector, f"signal '{name}' of structure with time '{path}'", time=key, group=key)
                self._signal(entry, own=(base + pick,), claims=(f"{label}{own}",) if label else ())

    def _dspace(self, path: str, node: Struct) -> None:
        """A dSPACE ControlDesk recording: rasters ``path.X(j)``, signals ``path.Y(i)``."""
        fields = node.elements[0]
        rasters = fields["X"].elements
        self.layouts.append(f"dSPACE recording '{path}' ({len(rasters)} raster{'s' if len(rasters) != 1 else ''})")
        for j, x in enumerate(rasters):
            key = f"{path}.X({j + 1})"
            data = x.get("Data")
            vector = Vector(data) if isinstance(data, Numeric) and data.is_vector() else None
            self.times[key] = TimeVector(key, vector, unit=text_of(x.get("Unit")) or None,
                                         why="" if vector else f"'{key}.Data' is no vector of times")  # fmt: skip
            self.groups[key] = Group(_DSPACE, key, text_of(x.get("Raster")) or text_of(x.get("Name")) or "", key)
        signals = fields["Y"].elements
        full = [text_of(y.get("Name")) or "" for y in signals]
        for i, y in enumerate(signals):
            struct = f"{path}.Y({i + 1})"
            data = y.get("Data")
            if not isinstance(data, Numeric) or not data.is_vector():
                self.others.append((struct, data.describe() if data is not None else "no Data"))
                continue
            name = full[i] if full[i] and full.count(full[i]) == 1 and full[i] not in self.entries else struct
            raster = _raster_of(y, rasters, len(Vector(data)))
            key = f"{path}.X({raster + 1})" if raster is not None else None
            entry = Entry(name, Vector(data), f"signal '{name}' ({struct})", time=key, group=key or struct,
                          unit=text_of(y.get("Unit")) or None)  # fmt: skip
            if key is None:
                self.times.setdefault(struct, TimeVector(struct, None, why=f"'{struct}' names no raster of '{path}.X'"))
                entry.time = struct
                self.groups.setdefault(struct, Group(_DSPACE, struct, "no raster", struct))
            short = _last_component(full[i])
            self._signal(entry, own=(struct,), claims=(short,) if short and short != name else ())

    # --- timing the plain signals -------------------------------------------------------------

    def _time_plain(self) -> None:
        """Give each plain signal its time vector: the mapping's, else the nearest ``t``/``time``/``Time``."""
        plain = [e for e in self.entries.values() if e.time is None]
        if self.time_source is not None:
            key = self.time_source
            vector = self.vector(key)
            self.times[key] = TimeVector(key, vector, why="" if vector else f"no vector '{key}'")
            for e in plain:
                e.time, e.group = key, key
            self.groups[key] = Group("time vector", key, "the mapping's time", key)
            self._mark_time(key)
            return
        # the vectors named like a time are timed last: by another only where none of them times a signal
        named = [e for e in plain if _last(e.name) in TIME_NAMES]
        for e in [e for e in plain if _last(e.name) not in TIME_NAMES] + named:
            if e.is_time:
                continue
            key = self._nearest_time(e)
            e.time = e.group = key if key is not None else "(none)"
            if key is not None and key not in self.times:
                self.times[key] = TimeVector(key, self.entries[key].vector)
                self.groups[key] = Group("time vector", key, "", key)
                self._mark_time(key)
        for e in named:
            if e.is_time:
                e.time = e.group = e.name
        if any(e.time == "(none)" for e in plain):
            why = ("no vector t, time or Time with as many samples in its struct or above it; name the time vector "
                   "in the map ([channels] time = \"...\")")  # fmt: skip
            self.times["(none)"] = TimeVector("(none)", None, why=why)
            self.groups["(none)"] = Group("signals", "without a time", why, "(none)")  # fmt: skip

    def _nearest_time(self, entry: Entry) -> str | None:
        for scope in entry.scopes:
            for name in TIME_NAMES:
                key = f"{scope}.{name}" if scope else name
                cand = self.entries.get(key)
                if (cand is not None and cand is not entry and cand.scopes and cand.vector.axis is None
                        and len(cand.vector) == len(entry.vector)):  # fmt: skip
                    return key
        return None

    def _mark_time(self, key: str) -> None:
        entry = self.entries.get(key)
        if entry is not None:
            entry.is_time = True

    def _settle_aliases(self) -> None:
        for alias, owners in self._claims.items():
            owners = list(dict.fromkeys(owners))
            if alias in self.entries or alias in self.aliases:  # a signal's own name is never another's
                continue
            if len(owners) == 1:
                self.aliases[alias] = owners[0]
                self.entries[owners[0]].aliases.insert(0, alias)
            else:
                self.ambiguous[alias] = owners

    # --- looking names up ---------------------------------------------------------------------

    def vector(self, name: str) -> Vector | None:
        """The vector a name gives: a signal's, or a time vector's (``eps_log.time``, ``rec.X(2)``)."""
        entry = self.entry(name)
        if entry is not None:
            return entry.vector
        tv = self.times.get(name)
        return tv.vector if tv is not None else None

    def entry(self, name: str) -> Entry | None:
        """The signal ``name`` is the primary name or an alias of, else ``None``."""
        return self.entries.get(name) or self.entries.get(self.aliases.get(name, ""))

    def names(self) -> list[str]:
        """The names of every signal (primary names, then their aliases), time vectors left out."""
        signals = [e for e in self.entries.values() if not e.is_time]
        return [e.name for e in signals] + [a for e in signals for a in e.aliases]

    def object_of(self, name: str) -> tuple[str, str] | None:
        """``(variable, class)`` of the undecoded object ``name`` is in (or names), else ``None``."""
        for var, cls in self.objects.items():
            if name == var or name.startswith((f"{var}.", f"{var}(")):
                return var, cls
        return None

    def check_length(self, entry: Entry, n_times: int, *, where: str) -> None:
        """Raise unless the signal has one sample per time."""
        n = len(entry.vector)
        if n != n_times:
            raise DataError(f"{where}: {entry.label} has {n} samples and its time '{entry.time}' {n_times}; "
                            "name the time vector of as many samples in the map ([channels] time = \"...\")")  # fmt: skip

    def ambiguity(self, name: str, *, path) -> ChannelError:
        owners = self.ambiguous[name]
        return ChannelError(f"{path}: signal '{name}' could be any of {', '.join(owners)}; name one in the map")


def _last_component(path: str) -> str:
    """``TBT`` of the block path ``Model Root/EPS/Sensors/TBT`` (also of ``"TBT"``: ControlDesk may quote it)."""
    parts = [p.strip().strip('"') for p in path.replace("\\", "/").split("/")]
    parts = [p for p in parts if p]
    return parts[-1] if parts else ""


def _last(name: str) -> str:
    """The last component of a signal's path: ``time`` of ``rig.rack.time``."""
    return name.rsplit(".", 1)[-1]


def _is_simulink(node: Struct) -> bool:
    if len(node.elements) != 1:
        return False
    fields = node.elements[0]
    signals = fields.get("signals")
    return "time" in fields and isinstance(signals, Struct) and "values" in signals.fields


def _is_dspace(node: Struct) -> bool:
    if len(node.elements) != 1:
        return False
    x, y = node.elements[0].get("X"), node.elements[0].get("Y")
    return (isinstance(x, Struct) and isinstance(y, Struct) and "Data" in x.fields and "Data" in y.fields
            and "Name" in y.fields)  # fmt: skip


def _raster_of(y: dict[str, Node], rasters: list[dict[str, Node]], n: int) -> int | None:
    """The raster (0-based index into ``X``) of signal ``y``: its ``XIndex``, else its ``Raster``, else its length."""
    index = y.get("XIndex")
    if isinstance(index, Numeric) and index.size == 1 and not index.complex:
        k = float(np.asarray(index.values()).ravel()[0])
        if k.is_integer() and 1 <= k <= len(rasters):
            return int(k) - 1
        return None
    if len(rasters) == 1:
        return 0
    name = text_of(y.get("Raster"))
    if name:
        same = [j for j, x in enumerate(rasters) if text_of(x.get("Raster")) == name]
        if len(same) == 1:
            return same[0]
    fits = [j for j, x in enumerate(rasters) if isinstance(x.get("Data"), Numeric) and x["Data"].size == n]
    return fits[0] if len(fits) == 1 else None
