"""MAT files of versions 4 and 5 (also 7, v5 with compressed elements) through :func:`scipy.io.loadmat`.

scipy is imported here only, when such a file is read.  Its values become
the nodes of :mod:`.tree`: structs from its structured arrays (the field
names in the dtype), cells from its object arrays, objects
(``MatlabObject``, ``MatlabOpaque``: MATLAB's classdef objects such as
``timeseries``, which scipy leaves undecoded) as :class:`~.tree.Opaque`.
"""

from __future__ import annotations

import warnings
import zlib
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from .tree import Cell, Node, Numeric, Opaque, Other, Struct, Text, said

#: What scipy raises on a cut or corrupt file (it checks little before it reads: a length past the end of the
#: data is an IndexError or a ValueError, a bad zlib stream zlib.error, an absurd size MemoryError, an array
#: class it does not know an UnboundLocalError from inside its reader).
READ_ERRORS = (ValueError, TypeError, KeyError, IndexError, OverflowError, MemoryError, EOFError, OSError,
               UnicodeDecodeError, zlib.error, NotImplementedError, UnboundLocalError)  # fmt: skip
#: The deepest nesting of structs and cells followed.
MAX_DEPTH = 64


def read_v5(path: Path, notes: list[str], *, headed: bool = True) -> dict[str, Node]:
    """The variables of a v4 or v5 MAT file, by name, in the file's order.

    ``headed``: the file starts with the v5 text header; without it, it is
    read as a version 4 file (which has none).

    Raises
    ------
    InputFileError
        scipy cannot read the file (cut, corrupt, or no MAT file at all).
    """
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError, MatReadWarning, matfile_version

    if not headed:
        try:
            with open(path, "rb") as fh:
                matfile_version(fh)  # a v4 file's first matrix header, checked for plausible values
        except (MatReadError, *READ_ERRORS) as exc:
            raise InputFileError(f"{path}: not a MAT file: no MATLAB 5.0 or 7.3 header, and no version 4 matrix "
                                 f"header either ({said(exc)})") from None  # fmt: skip
    try:
        with warnings.catch_warnings(record=True) as caught, open(path, "rb") as fh:
            warnings.simplefilter("always")
            raw = loadmat(fh, struct_as_record=True, squeeze_me=False, chars_as_strings=True, mat_dtype=False)
    except (MatReadError, *READ_ERRORS) as exc:
        if isinstance(exc, UnboundLocalError):
            exc = ValueError("an array of a class scipy does not know")
        what = "MAT file" if headed else "version 4 MAT file"
        raise InputFileError(f"{path}: not a readable {what} (cut short or corrupt?): {said(exc)}") from None
    for w in [w for w in caught if issubclass(w.category, MatReadWarning)][:1]:
        notes.append(f"{path}: scipy.io says: {said(w.message)}")
    out: dict[str, Node] = {}
    try:
        for name, value in raw.items():
            if name.startswith("__"):  # __header__, __version__, __globals__, __function_workspace__
                continue
            node = to_node(value, 0)
            if isinstance(node, Opaque) and name in ("None", ""):
                name = _opaque_name(value) or name  # scipy before 1.18 keeps an object's name in its first field
            out[name] = node
    except READ_ERRORS as exc:
        raise InputFileError(f"{path}: corrupt MAT file: {said(exc)}") from None
    return out


def _opaque_name(value) -> str | None:
    try:
        raw = value[0]["s0"] if "s0" in (value.dtype.names or ()) else None
    except (IndexError, KeyError, ValueError):
        return None
    return raw.decode("ascii", "replace") if isinstance(raw, bytes) and raw else None


def to_node(value, depth: int) -> Node:
    """The :mod:`.tree` node of a value scipy read (MATLAB's shape kept: ``squeeze_me=False``)."""
    from scipy.io.matlab import MatlabFunction, MatlabObject, MatlabOpaque

    if isinstance(value, MatlabOpaque):
        return Opaque(_opaque_class(value))
    if isinstance(value, MatlabObject):
        return Opaque(str(getattr(value, "classname", "") or "object"))
    if isinstance(value, MatlabFunction):
        return Other("function handle")
    if not isinstance(value, np.ndarray):
        return Other("sparse matrix" if hasattr(value, "tocsc") else type(value).__name__)
    if depth > MAX_DEPTH:
        return Other("nested too deep")
    kind = value.dtype.kind
    if value.dtype.names is not None:
        names = list(value.dtype.names)
        elements = [{n: to_node(el[n], depth + 1) for n in names} for el in value.ravel(order="F")]
        return Struct(tuple(value.shape), names, elements)
    if kind == "U":
        return Text("\n".join(str(s) for s in value.ravel()))
    if kind == "O":
        return Cell(tuple(value.shape), [to_node(v, depth + 1) for v in value.ravel(order="F")])
    if kind in "biufc":
        shape = tuple(value.shape) if value.ndim >= 2 else (*value.shape, 1)[:2]
        arr = value.reshape(shape)
        return Numeric(shape, _mclass(value.dtype), lambda a=arr: a, complex=kind == "c")
    return Other(f"{value.dtype} array")


def _opaque_class(value) -> str:
    """The class of a ``MatlabOpaque`` (``s2`` before scipy 1.18, ``_Class`` since)."""
    names = value.dtype.names or ()
    for key in ("_Class", "s2"):
        if key in names:
            try:
                raw = value.ravel()[0][key]
            except (IndexError, KeyError, ValueError):
                continue
            text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
            return "".join(c if c.isprintable() else "?" for c in text[:80]) or "opaque"
    return "opaque"


_MCLASS = {"f8": "double", "f4": "single", "c16": "double", "c8": "single", "b1": "logical"}


def _mclass(dtype: np.dtype) -> str:
    code = f"{dtype.kind}{dtype.itemsize}"
    if code in _MCLASS:
        return _MCLASS[code]
    return f"{'u' if dtype.kind == 'u' else ''}int{8 * dtype.itemsize}"
