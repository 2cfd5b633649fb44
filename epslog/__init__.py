"""epslog: offline analysis of electric power steering testbed logs.

The pipeline, one subpackage a stage::

    io/ (read a log)  ->  align/ (one time base)  ->  observers/ (T_d, omega_t, F)
      ->  references/  ->  metrics/  ->  outputs/ (tables, reports, .rrd)

and sim/ to simulate scenarios with known ground truth.  Importing
``epslog`` is cheap: the heavy libraries (pandas, pyarrow, numba, rerun) are
imported by the functions that need them.
"""

__version__ = "0.1.0"
