"""Message types of a bag: one rosbags typestore per file, field paths and their getters.

The typestore holds the definitions the bag stores (ROS 2 ``message_definition``
or metadata, ROS 1 connection ``message_definition``), and for a type the bag
does not define, the standard one (std_msgs, sensor_msgs, geometry_msgs, ...)
of rosbags' store of the bag's ROS version, with its dependencies.  A field
path is checked against the type's definition before any message is decoded,
so a wrong name fails at once with the nearest names.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from operator import attrgetter, itemgetter
from pathlib import Path

import numpy as np

from ...errors import ChannelError, InputFileError, did_you_mean
from ..mcap.fields import tokens

#: The ROS primitive types that are numbers (and the numpy type a signal of each is collected in).
NUMBER_TYPES = {
    "bool": np.bool_, "byte": np.int64, "char": np.int64, "octet": np.int64,
    "int8": np.int64, "uint8": np.int64, "int16": np.int64, "uint16": np.int64,
    "int32": np.int64, "uint32": np.int64, "int64": np.int64, "uint64": np.uint64,
    "float32": np.float64, "float64": np.float64,
}  # fmt: skip
_SEC = ("sec", "secs")
_NSEC = ("nanosec", "nsec", "nsecs")

# Nodetype values of rosbags.typesys.base.Nodetype: a primitive, a message, a fixed array, a sequence
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4


def _parse_definition(connection) -> dict:
    """The types a connection's stored definition declares (the parse of rosbags' AnyReader)."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    msgdef = connection.msgdef
    if msgdef.format == MessageDefinitionFormat.MSG:
        return get_types_from_msg(msgdef.data, connection.msgtype)
    sep = "=" * 80 + "\n"
    if not msgdef.data.startswith(f"{sep}IDL: "):
        return get_types_from_idl(msgdef.data)
    out: dict = {}
    for part in msgdef.data.split(sep)[1:]:
        out.update(get_types_from_idl(part.split("\n", 1)[1]))
    return out


def _with_dependencies(fielddefs: dict, name: str, out: dict) -> None:
    """Add type ``name`` of ``fielddefs`` and every type it refers to, to ``out``."""
    if name in out or name not in fielddefs:
        return
    out[name] = fielddefs[name]
    for _, desc in fielddefs[name][1]:
        while desc[0] in (_ARRAY, _SEQUENCE):
            desc = desc[1][0]
        if desc[0] == _NAME:
            _with_dependencies(fielddefs, desc[1], out)


def build_typestore(path: Path, connections: Sequence, *, ros1: bool) -> tuple[object, dict[str, str]]:
    """The typestore of a bag's ``connections``, and the types it cannot decode with the reason.

    Returns
    -------
    typestore : rosbags.typesys.store.Typestore
    unknown : dict of str to str
        Message type to why it has no definition.

    Raises
    ------
    InputFileError
        A stored definition that does not parse.
    """
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, TypesysError, get_typestore

    typs: dict = {}
    for conn in connections:
        if conn.msgdef.format == MessageDefinitionFormat.NONE or conn.msgtype in typs:
            continue
        try:
            typs.update(_parse_definition(conn))
        except (TypesysError, ValueError, IndexError) as exc:
            raise InputFileError(
                f"{path}: topic '{conn.topic}': the definition of '{conn.msgtype}' stored in the bag does not "
                f"parse ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
            ) from None
    base = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST).fielddefs
    for conn in connections:
        if conn.msgtype not in typs:
            _with_dependencies(base, conn.msgtype, typs)
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
    except TypesysError as exc:
        raise InputFileError(f"{path}: the message definitions stored in the bag disagree: {exc}") from None
    unknown = {c.msgtype: "neither defined in the bag nor a standard ROS message"
               for c in connections if c.msgtype not in store.fielddefs}  # fmt: skip
    return store, unknown


def _type_name(desc) -> str:
    if desc[0] == _BASE:
        return desc[1][0]
    if desc[0] == _NAME:
        return desc[1]
    return _type_name(desc[1][0]) + "[]"


def leaves(store, msgtype: str, prefix: str = "") -> list[tuple[str, str]]:
    """``(field path, ROS type)`` of every primitive field of ``msgtype``; arrays as ``field[]``."""
    out = []
    for name, desc in store.fielddefs[msgtype][1]:
        path = f"{prefix}.{name}" if prefix else name
        if desc[0] == _NAME:
            out.extend(leaves(store, desc[1], path))
        elif desc[0] == _BASE:
            out.append((path, desc[1][0]))
        else:
            out.append((path + "[]", _type_name(desc[1][0])))
    return out


def is_number(typ: str) -> bool:
    """Whether the ROS type name :func:`leaves` gives is a number's."""
    return typ in NUMBER_TYPES


@dataclass(frozen=True)
class FieldPath:
    """A field path checked against a message type.

    Attributes
    ----------
    path : str
        ``twist.angular.z``, ``velocity[0]``.
    type : str
        The ROS type of the field (``float64``; a message type for a struct).
    steps : tuple
        Attribute names (dotted, as the deserialised objects name them) and array indexes.
    indexed : bool
        Whether an array element is on the way (its value may be missing in some messages).
    """

    path: str
    type: str
    steps: tuple
    indexed: bool

    def getter(self) -> Callable[[Iterable], Iterable]:
        """A function of messages to the field's values (the C-level ``map`` of attribute and item getters)."""
        from rosbags.typesys.base import normalize_fieldname

        getters = []
        run: list[str] = []
        for step in self.steps:
            if isinstance(step, str):
                run.append(normalize_fieldname(step))
                continue
            if run:
                getters.append(attrgetter(".".join(run)))
                run = []
            getters.append(itemgetter(step))
        if run:
            getters.append(attrgetter(".".join(run)))

        def values(messages: Iterable) -> Iterable:
            it = messages
            for g in getters:
                it = map(g, it)
            return it

        return values


def field_path(store, where: str, msgtype: str, path: str) -> FieldPath:
    """``path`` in messages of ``msgtype`` (``where`` names the topic in messages).

    Raises
    ------
    ChannelError
        No such field, an index on a field that is not an array, a path that is not a field path.
    """
    try:
        steps = tokens(path)
    except ChannelError as exc:
        raise ChannelError(f"{where}: {exc}") from None
    desc = (_NAME, msgtype)
    done = where
    indexed = False
    for step in steps:
        if isinstance(step, str):
            if desc[0] != _NAME:
                raise ChannelError(f"{done} is a {_type_name(desc)}, it has no field '{step}'")
            fields = dict(store.fielddefs[desc[1]][1])
            if step not in fields:
                raise ChannelError(f"{done} ({desc[1]}) has no field '{step}'{did_you_mean(step, fields)}")
            desc = fields[step]
            done += f".{step}"
        else:
            if desc[0] not in (_ARRAY, _SEQUENCE):
                raise ChannelError(f"{done} is a {_type_name(desc)}, not an array; it has no element [{step}]")
            if desc[0] == _ARRAY and step >= desc[1][1]:
                raise ChannelError(f"{done} is an array of {desc[1][1]}; it has no element [{step}]")
            desc = desc[1][0]
            indexed = True
            done += f"[{step}]"
    return FieldPath(path=path, type=_type_name(desc), steps=tuple(steps), indexed=indexed)


def stamp_fields(store, msgtype: str, path: str) -> tuple[str, str] | None:
    """The seconds and nanoseconds fields of the time struct at ``path`` (``header.stamp``), or ``None``."""
    node = msgtype
    for step in path.split("."):
        fields = dict(store.fielddefs[node][1])
        desc = fields.get(step)
        if desc is None or desc[0] != _NAME:
            return None
        node = desc[1]
    names = [n for n, _ in store.fielddefs[node][1]]
    sec = next((n for n in _SEC if n in names), None)
    nsec = next((n for n in _NSEC if n in names), None)
    return (f"{path}.{sec}", f"{path}.{nsec}") if sec and nsec else None
