"""Turning Arrow columns into float64 arrays, with errors that name the first bad row."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import DataError


def arrow_to_numpy(column) -> np.ndarray:
    """An Arrow array or chunked array as numpy, without pyarrow's pandas shim.

    pyarrow's ``to_numpy`` imports pandas (a third of a second at start-up)
    on its way; for float64 and int64 data this reads the values buffer
    directly (nulls become NaN for floats; integer columns must have none),
    without a copy for a single chunk (then read-only).
    """
    import pyarrow as pa

    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    parts = [_chunk_to_numpy(c) for c in chunks]
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return np.empty(0, dtype=_DTYPES.get(str(column.type), np.float64))
    return np.concatenate(parts)


#: Arrow types whose values buffer numpy reads as it is.
_DTYPES = {
    "double": np.float64, "float": np.float32,
    "int8": np.int8, "int16": np.int16, "int32": np.int32, "int64": np.int64,
    "uint8": np.uint8, "uint16": np.uint16, "uint32": np.uint32, "uint64": np.uint64,
}  # fmt: skip


def _chunk_to_numpy(arr) -> np.ndarray:
    dtype = _DTYPES.get(str(arr.type))
    if dtype is None:
        return arr.to_numpy(zero_copy_only=False)
    if arr.null_count:
        import pyarrow.compute as pc  # 65 ms to import: only where there are nulls

        if dtype is not np.float64:
            raise ValueError(f"{arr.type} column with nulls")
        arr = pc.fill_null(arr, float("nan"))
    data = arr.buffers()[1]
    return np.frombuffer(data, dtype=dtype, count=len(arr), offset=arr.offset * np.dtype(dtype).itemsize)


def column_to_float(column, *, name: str, source: str, where: Callable[[int], str]) -> np.ndarray:
    """Convert one Arrow (chunked) array to float64.

    Numbers of any width convert; a null is NaN (caught later if the channel
    is required); anything else raises :class:`DataError` naming the first
    value that is not a number.
    """
    import pyarrow as pa

    typ = column.type
    if str(typ) in _DTYPES and (column.null_count == 0 or pa.types.is_float64(typ)):
        # numbers read from their buffer (no pyarrow.compute import for a cast: 65 ms)
        return np.ascontiguousarray(arrow_to_numpy(column), dtype=np.float64)
    if pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ) or pa.types.is_null(typ):
        arr = column.cast(pa.float64()) if not pa.types.is_float64(typ) else column
        return np.ascontiguousarray(arrow_to_numpy(arr), dtype=np.float64)
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        import pyarrow.compute as pc

        text = pc.utf8_trim_whitespace(column)
        try:
            arr = pc.cast(text, pa.float64())
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            values = text.to_pylist()
            for row, value in enumerate(values):
                if value is None or value == "":
                    continue
                try:
                    float(value.replace("_", "!"))  # Python's float takes 1_000, Arrow's cast does not
                except ValueError:
                    raise DataError(
                        f"{source}: column '{name}', {where(row)}: {value[:40]!r} is not a number"
                    ) from None
            try:
                arr = pc.cast(pc.if_else(pc.equal(text, ""), None, text), pa.float64())
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
                raise DataError(f"{source}: column '{name}': {str(exc).splitlines()[0][:120]}") from None
        return np.ascontiguousarray(arrow_to_numpy(arr), dtype=np.float64)
    raise DataError(f"{source}: column '{name}' has type {typ}, not numbers")


def float64_array(values: np.ndarray):
    """A float64 numpy array as an Arrow array, without a copy and without pyarrow's pandas shim.

    ``pyarrow.array`` of a numpy array imports pandas (a third of a second)
    to check for pandas types; this wraps the array's buffer instead.  NaN
    stays a NaN value (not a null), as with ``pyarrow.array``.  The Arrow
    array keeps the numpy array alive.
    """
    import pyarrow as pa

    arr = np.ascontiguousarray(values, dtype=np.float64)
    return pa.Array.from_buffers(pa.float64(), arr.shape[0], [None, pa.py_buffer(arr)])
