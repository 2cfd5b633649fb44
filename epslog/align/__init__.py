"""Putting a file's columns onto one checked time base: the align step of the pipeline.

:func:`align` takes channels on their own clocks (multi-rate files) and
returns one :class:`~epslog.log.Log`; :func:`to_log` is the single-clock
case for a table with canonical column names.
"""

from .series import DEFAULT_GAP_FACTOR, FILL_POLICIES, Clock, Series, align
from .timebase import check_time, to_log

__all__ = ["DEFAULT_GAP_FACTOR", "FILL_POLICIES", "Clock", "Series", "align", "check_time", "to_log"]
