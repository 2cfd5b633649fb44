"""The variables of a MAT file as one tree, whichever library read them.

scipy.io (v4, v5) and h5py (v7.3) hand over MATLAB's values in shapes of
their own; :mod:`.v5` and :mod:`.hdf5` turn them into these nodes, so that
the naming rules (:mod:`.catalogue`) see one layout.  Shapes are MATLAB's
(rows first, at least two dimensions), element lists in MATLAB's linear
order (column-major), so that ``signals(2)`` is the element MATLAB calls so.
A numeric array is read when it is asked for (:meth:`Numeric.values`):
an HDF5 file's datasets stay on disk until then.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class Numeric:
    """A numeric or logical array.

    Attributes
    ----------
    shape : tuple of int
        MATLAB's dimensions (``(1, n)`` for a row vector).
    mclass : str
        MATLAB's class: ``"double"``, ``"single"``, ``"int16"``, ``"logical"``...
    load : callable
        ``() -> ndarray`` of ``shape``, the values as stored.
    complex : bool
        Whether the values are complex (not a signal).
    """

    shape: tuple[int, ...]
    mclass: str
    load: Callable[[], np.ndarray]
    complex: bool = False
    _cache: list[np.ndarray] = field(default_factory=list, repr=False)

    def values(self) -> np.ndarray:
        """The array, MATLAB's shape (read once)."""
        if not self._cache:
            self._cache.append(self.load())
        return self._cache[0]

    @property
    def size(self) -> int:
        """The number of elements."""
        return int(np.prod(self.shape)) if self.shape else 0

    def is_vector(self) -> bool:
        """A row or column of at least two real numbers."""
        return not self.complex and len(self.shape) == 2 and min(self.shape) == 1 and max(self.shape) >= 2

    def is_matrix(self) -> bool:
        """Columns of samples: two dimensions, at least two of each, real."""
        return not self.complex and len(self.shape) == 2 and min(self.shape) >= 2

    def describe(self) -> str:
        """``1x3001 double``: MATLAB's way to say what it is."""
        return "x".join(str(d) for d in self.shape) + f" {'complex ' if self.complex else ''}{self.mclass}"


@dataclass(eq=False)
class Text:
    """A char array (a row: one string; several rows: joined by newlines)."""

    value: str

    def describe(self) -> str:
        return "char"


@dataclass(eq=False)
class Struct:
    """A struct or struct array.

    Attributes
    ----------
    shape : tuple of int
        MATLAB's dimensions of the array (``(1, 1)`` for a plain struct).
    fields : list of str
        The field names, in the file's order.
    elements : list of dict of str to node
        Each element's fields, in MATLAB's linear order.
    """

    shape: tuple[int, ...]
    fields: list[str]
    elements: list[dict[str, Node]]

    def describe(self) -> str:
        return "x".join(str(d) for d in self.shape) + " struct"


@dataclass(eq=False)
class Cell:
    """A cell array: its items in MATLAB's linear order."""

    shape: tuple[int, ...]
    items: list[Node]

    def describe(self) -> str:
        return "x".join(str(d) for d in self.shape) + " cell"


@dataclass(eq=False)
class Opaque:
    """A MATLAB object no Python reader decodes (``timeseries``, ``Simulink.SimulationData.Dataset``, ``string``)."""

    mclass: str

    def describe(self) -> str:
        return f"{self.mclass} object"


@dataclass(eq=False)
class Other:
    """A value that holds no signal and needs no decoding: a sparse matrix, a function handle, an empty array."""

    what: str

    def describe(self) -> str:
        return self.what


Node = Numeric | Text | Struct | Cell | Opaque | Other


def text_of(node: Node | None) -> str | None:
    """The string a char node holds (a one-element cell of one too), else ``None``."""
    if isinstance(node, Cell) and len(node.items) == 1:
        node = node.items[0]
    return node.value if isinstance(node, Text) else None


def said(exc: BaseException) -> str:
    """A library's exception as a message may quote it: its first line, printable, at most 120 characters."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    text = "".join(c if c.isprintable() else "?" for c in text[:480])
    return text if len(text) <= 120 else text[:119] + "\u2026"
