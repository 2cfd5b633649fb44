"""Writers of test logs in every format epslog reads, for its tests, sample logs and benchmarks.

As ``numpy.testing`` is to numpy: nothing in epslog's commands or library
imports this package (a test of the codebase checks), so the readers never
depend on the writers they are tested against.  :mod:`.writers` writes a
log (a :class:`~epslog.log.Log` or columns) as CSV, Parquet, MCAP (JSON,
protobuf, ROS 2), MDF 4, ROS bags and CAN traces with a DBC.
"""
