"""Putting a file's channels onto one checked time base: the align step of the pipeline.

:func:`align` takes channels on their own clocks (one clock for a table,
one per topic or data group for MCAP and MDF4), checks the timestamps and
values, and returns one :class:`~epslog.log.Log`.  The names below are
imported on first use, so that :mod:`.policies` loads no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {"DEFAULT_GAP_FACTOR": "series", "Clock": "series", "Series": "series", "align": "series",
            "FILL_POLICIES": "policies"}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
