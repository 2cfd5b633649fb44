"""Turning Arrow columns into float64 arrays, with errors that name the first bad row."""

from __future__ import annotations

import numpy as np

from ..errors import DataError


def column_to_float(column, *, name: str, source: str, where) -> np.ndarray:
    """Convert one Arrow (chunked) array to float64.

    Numbers of any width convert; a null is NaN (caught later if the channel
    is required); anything else raises :class:`DataError` naming the first
    value that is not a number.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    typ = column.type
    if pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ) or pa.types.is_null(typ):
        arr = column.cast(pa.float64()) if not pa.types.is_float64(typ) else column
        return np.ascontiguousarray(arr.to_numpy(zero_copy_only=False), dtype=np.float64)
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        text = pc.utf8_trim_whitespace(column)
        try:
            arr = pc.cast(text, pa.float64())
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            values = text.to_pylist()
            for row, value in enumerate(values):
                if value is None or value == "":
                    continue
                try:
                    float(value)
                except ValueError:
                    raise DataError(
                        f"{source}: column '{name}', {where(row)}: {value!r} is not a number"
                    ) from None
            arr = pc.cast(pc.if_else(pc.equal(text, ""), None, text), pa.float64())
        return np.ascontiguousarray(arr.to_numpy(zero_copy_only=False), dtype=np.float64)
    raise DataError(f"{source}: column '{name}' has type {typ}, not numbers")
