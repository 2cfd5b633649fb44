"""Putting a file's columns onto one checked time base: the align step of the pipeline."""

from .timebase import check_time, to_log

__all__ = ["check_time", "to_log"]
