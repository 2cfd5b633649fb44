"""The raw columns a reader returns, before the time base is checked."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class Table:
    """Columns of one file, float64, all of one length.

    Attributes
    ----------
    columns : dict of str to ndarray, shape (n,)
        The file's numeric columns under their names in the file.
    source : str
        The file's path.
    row_offset : int
        Line number of the first data row in the file, minus one (for CSV,
        where error messages give lines as well as rows); 0 where lines mean
        nothing.
    units : dict of str to str
        Units stored in the file, where it stores any.
    """

    columns: dict[str, np.ndarray]
    source: str
    row_offset: int = 0
    units: dict[str, str] = field(default_factory=dict)

    def where(self, row: int) -> str:
        """``row N`` (1-based data row) and, for text files, the file line."""
        if self.row_offset:
            return f"row {row + 1} (line {row + 1 + self.row_offset})"
        return f"row {row + 1}"
