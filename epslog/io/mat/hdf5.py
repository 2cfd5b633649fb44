"""MAT files of version 7.3 (HDF5) through h5py, in MATLAB's own layout.

MATLAB writes a 512-byte user block (its text header, as in v5) and then
an HDF5 file whose every variable carries a ``MATLAB_class`` attribute:

- numeric and logical arrays are datasets, transposed (HDF5 stores C order:
  a MATLAB ``1x3001`` row is an HDF5 ``(3001, 1)`` dataset);
- char arrays are ``uint16`` datasets of UTF-16 code units;
- an empty array is a dataset of its dimensions with ``MATLAB_empty = 1``;
- a struct is a group, its fields the members (named in order by the
  ``MATLAB_fields`` attribute); a struct array is a group whose every field
  is a dataset of object references, one per element, into ``#refs#``;
- a cell array is a dataset of object references (``MATLAB_class = 'cell'``);
- objects (``timeseries``, ``string``, ``Simulink.SimulationData.Dataset``)
  are ``uint32`` datasets with ``MATLAB_object_decode`` whose contents live
  in ``#subsystem#``, a layout MATLAB does not document: they are reported,
  not decoded.

h5py is imported here only.  Datasets are read when a signal asks for them.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from .tree import Cell, Node, Numeric, Opaque, Other, Struct, Text, said

#: The HDF5 format signature, at the start of the file or of the HDF5 part after a user block.
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: The MATLAB classes stored as plain numeric datasets.
NUMERIC = frozenset({"double", "single", "logical", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
                     "uint64"})  # fmt: skip
#: What h5py raises on a damaged file: HDF5's errors are OSError (and KeyError, ValueError for bad names and
#: references); an absurd size, MemoryError.
READ_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError, IndexError, MemoryError, OverflowError)
#: The deepest nesting of structs and cells followed (references may even form a cycle in a corrupt file).
MAX_DEPTH = 64
#: How many times its size a file's compressed data may claim to expand to (deflate's limit is about 1032).
MAX_EXPANSION = 1100
#: The most values (arrays, structs, cells and their items) one file may hold.
MAX_NODES = 1_000_000


class Hdf5Mat:
    """An opened v7.3 MAT file: its variables as :mod:`.tree` nodes, read lazily."""

    def __init__(self, path: Path):
        import h5py

        self.path = path
        self.size = path.stat().st_size
        try:
            self.file = h5py.File(path, "r")
        except READ_ERRORS as exc:
            raise InputFileError(f"{path}: not a readable MAT 7.3 (HDF5) file (cut short or corrupt?): "
                                 f"{said(exc)}") from None  # fmt: skip
        self._ref = h5py.ref_dtype
        self._group = h5py.Group
        self._memo: dict[str, Node] = {}  # what a reference points to, by the object's name: each read once
        self._nodes = 0

    @contextlib.contextmanager
    def guard(self, what: str):
        """Turn h5py's errors while reading ``what`` into one :class:`InputFileError`."""
        try:
            yield
        except READ_ERRORS as exc:
            raise InputFileError(f"{self.path}: cannot read {what} (corrupt or cut-short MAT file): "
                                 f"{said(exc)}") from None  # fmt: skip

    def variables(self) -> dict[str, Node]:
        """The file's variables by name (``#refs#`` and ``#subsystem#`` are MATLAB's own, not variables)."""
        with self.guard("its list of variables"):
            names = [n for n in self.file.keys() if not n.startswith("#")]
        out = {}
        for name in names:
            with self.guard(f"variable '{name}'"):
                out[name] = self.node(self.file[name], name, 0)
        return out

    def close(self) -> None:
        with contextlib.suppress(*READ_ERRORS):
            self.file.close()

    def node(self, obj, name: str, depth: int) -> Node:
        """The node of the HDF5 object ``obj`` (named ``name`` in messages)."""
        if depth > MAX_DEPTH:
            return Other("nested too deep")
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise InputFileError(f"{self.path}: corrupt MAT file: more than {MAX_NODES} values in its cells and structs")
        cls = _text_attr(obj, "MATLAB_class")
        if isinstance(obj, self._group):
            if "MATLAB_sparse" in obj.attrs:
                return Other("sparse matrix")
            return self._struct(obj, name, depth) if cls in (None, "struct") else Opaque(cls)
        if _int_attr(obj, "MATLAB_empty"):
            return Text("") if cls == "char" else Other(f"empty {cls or 'array'}")
        if cls == "char":
            return Text(self._chars(obj, name))
        if cls == "cell" or (cls is None and obj.dtype == self._ref):
            refs = self._array(obj, name)
            items = [self._deref(r, f"{name}{{{k + 1}}}", depth + 1) for k, r in enumerate(refs.ravel())]
            return Cell(_shape(obj), items)
        if cls == "function_handle":
            return Other("function handle")
        if "MATLAB_object_decode" in obj.attrs or (cls is not None and cls not in NUMERIC):
            return Opaque(cls or "object")
        names = obj.dtype.names or ()
        if obj.dtype.kind not in "biuf" and set(names) != {"real", "imag"}:
            return Other(f"{obj.dtype} dataset")
        shape = _shape(obj)
        return Numeric(shape, cls or "double", lambda: self._matlab_array(obj, name, shape), complex=bool(names))

    def _struct(self, group, name: str, depth: int) -> Struct:
        fields = _field_names(group) or list(group.keys())
        members = {f: group[f] for f in fields if f in group}
        refs = [m for m in members.values() if not isinstance(m, self._group) and m.dtype == self._ref
                and _text_attr(m, "MATLAB_class") != "cell"]  # fmt: skip
        if not members or len(refs) < len(members):
            children = {f: self.node(m, f"{name}.{f}", depth + 1) for f, m in members.items()}
            return Struct((1, 1), list(members), [children])
        # a struct array: each field one reference per element, in MATLAB's order
        shape = _shape(refs[0])
        columns = {f: self._array(m, f"{name}.{f}").ravel() for f, m in members.items()}
        count = int(np.prod(shape))
        if any(c.size != count for c in columns.values()):
            raise InputFileError(f"{self.path}: corrupt MAT file: the fields of struct array '{name}' differ in size")
        elements = [{f: self._deref(c[k], f"{name}({k + 1}).{f}", depth + 1) for f, c in columns.items()}
                    for k in range(count)]  # fmt: skip
        return Struct(shape, list(members), elements)

    def _deref(self, ref, name: str, depth: int) -> Node:
        """The node an object reference points to: read once however many references share it, and a
        reference back to an object being read (a cycle, in a corrupt file) not followed."""
        target = self.file[ref]
        key = target.name
        if key in self._memo:
            return self._memo[key]
        self._memo[key] = Other("reference cycle")
        node = self._memo[key] = self.node(target, name, depth)
        return node

    def _array(self, ds, name: str) -> np.ndarray:
        """The dataset's values as HDF5 stores them (C order), after checking the file can hold them."""
        claimed = int(ds.size) * int(ds.dtype.itemsize)
        if claimed > MAX_EXPANSION * self.size + (64 << 20):
            raise InputFileError(f"{self.path}: corrupt MAT file: '{name}' claims {claimed} bytes of data, more than "
                                 f"a file of {self.size} bytes holds")  # fmt: skip
        return np.asarray(ds[()])

    def _matlab_array(self, ds, name: str, shape: tuple[int, ...]) -> np.ndarray:
        with self.guard(f"'{name}'"):
            arr = self._array(ds, name)
        return (arr.T if arr.ndim >= 2 else arr).reshape(shape)

    def _chars(self, ds, name: str) -> str:
        arr = np.atleast_2d(self._array(ds, name)).T  # rows of UTF-16 code units
        rows = ["".join(chr(int(c)) for c in row) for row in arr.astype(np.uint32)]
        return "\n".join(rows).encode("utf-16", "surrogatepass").decode("utf-16", "replace")


def _shape(ds) -> tuple[int, ...]:
    """MATLAB's dimensions of a dataset: HDF5's reversed, at least two."""
    dims = tuple(int(d) for d in reversed(ds.shape))
    return dims if len(dims) >= 2 else (*dims, 1, 1)[:2]


def _text_attr(obj, key: str) -> str | None:
    value = obj.attrs.get(key)
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.ravel()[0] if value.size else b""
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    return "".join(c if c.isprintable() else "?" for c in str(value)[:80])


def _int_attr(obj, key: str) -> int:
    value = obj.attrs.get(key)
    try:
        return int(np.asarray(value).ravel()[0]) if value is not None else 0
    except (TypeError, ValueError, IndexError):
        return 0


def _field_names(group) -> list[str]:
    """The ``MATLAB_fields`` attribute: a variable-length array of single characters per field."""
    value = group.attrs.get("MATLAB_fields")
    if value is None:
        return []
    out = []
    for item in np.asarray(value, dtype=object).ravel():
        chars = item if isinstance(item, np.ndarray) else np.asarray([item])
        out.append(b"".join(bytes(c) for c in chars.ravel()).decode("utf-8", "replace"))
    return out
