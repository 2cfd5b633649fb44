"""Putting a file's channels onto one checked time base: the align step of the pipeline.

:func:`align` takes channels on their own clocks (one clock for a table,
one per topic or data group for MCAP and MDF4), checks the timestamps and
values, and returns one :class:`~epslog.log.Log`.
"""

from .series import DEFAULT_GAP_FACTOR, FILL_POLICIES, Clock, Series, align

__all__ = ["DEFAULT_GAP_FACTOR", "FILL_POLICIES", "Clock", "Series", "align"]
