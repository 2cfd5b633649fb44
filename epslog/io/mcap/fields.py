"""Field paths: ``header.stamp``, ``wheels[2].speed``, and the field types of decoded messages."""

from __future__ import annotations

import re

from ...errors import ChannelError

_TOKEN = re.compile(r"\.?([^.\[\]]+)|\[(\d+)\]")


def tokens(path: str) -> list[str | int]:
    """The field names and array indexes of a field path: ``a.b[2]`` is ``["a", "b", 2]``."""
    out: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if not m:
            raise ChannelError(f"'{path}' is not a field path (name.name[index])")
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    return out


def is_number_type(typ) -> bool:
    """Whether the Arrow type ``typ`` holds numbers (integers, floats, booleans)."""
    import pyarrow as pa

    return pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_boolean(typ)


def leaves(typ, prefix: str = "") -> list[tuple[str, str]]:
    """``(path, type)`` of every field of a struct type; arrays are listed as ``field[]``."""
    import pyarrow as pa

    out = []
    for f in typ:
        path = f"{prefix}.{f.name}"
        if pa.types.is_struct(f.type):
            out.extend(leaves(f.type, path))
        elif pa.types.is_list(f.type) or pa.types.is_large_list(f.type) or pa.types.is_fixed_size_list(f.type):
            out.append((path + "[]", str(f.type.value_type)))
        else:
            out.append((path, str(f.type)))
    return out



def is_numeric_type_name(typ: str) -> bool:
    """Whether the type name :func:`leaves` gives (``"double"``, ``"int32"``) is a number's."""
    return typ.startswith(("int", "uint", "float", "double", "bool", "halffloat"))
