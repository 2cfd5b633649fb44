"""MATLAB MAT files: version 4, 5 (also 6 and 7, compressed) through scipy.io, 7.3 (HDF5) through h5py.

The version is found from the file's first bytes: v5 begins with its
128-byte text header (``MATLAB 5.0 MAT-file``), v7.3 with the same kind of
header in a 512-byte user block before the HDF5 data; a file without either
is read as a v4 file (which has no header).  An HDF5 file that is not a MAT
file is refused as such.  scipy and h5py are imported only when such a file
is read.

Signal names (the ``source`` of a mapping entry; ``epslog info FILE`` lists
them):

- a numeric vector, row or column, is named by its path: ``VAR``,
  ``VAR.FIELD``, ``VAR.A.B`` in nested structs, ``VAR(i).FIELD`` in a struct
  array (1-based, MATLAB's order).  A matrix gives one signal per column,
  ``VAR(:,j)``, or per row, ``VAR(i,:)``, whichever dimension is longer;
- such signals are timed by the vector the mapping's ``time`` entry names
  (with its unit, scale and offset), else by the nearest vector named
  ``t``, ``time`` or ``Time`` with as many samples, in seconds: in the
  signal's own struct, then in each struct above it, then at the top level;
- a Simulink "Structure With Time" (``VAR.time``, ``VAR.signals(i).values``
  with ``.label`` and ``.blockName``, as the To Workspace block and scope
  logging save it) gives ``VAR.LABEL``, and ``LABEL`` alone where no other
  signal of the file claims that name; a multi-column ``values`` (a muxed or
  vector signal) gives one signal per column, ``VAR.LABEL(j)`` and
  ``LABEL(j)``.  ``VAR.signals(i).values`` (``VAR.signals(i).values(:,j)``)
  names each signal too, also one without a label; all are on ``VAR.time``;
- a dSPACE ControlDesk recording (``REC.X(j)`` rasters with ``Data``;
  ``REC.Y(i)`` signals with ``Name``, ``Data``, ``Unit``, ``Raster``,
  ``XIndex``) gives each signal by its full ``Name``
  (``Model Root/EPS/Sensors/TBT``), by the last component of that path
  where unique (``TBT``), and as ``REC.Y(i)``; it is on the raster its
  ``XIndex`` names (else the one of its ``Raster``), in the unit of its
  ``Unit``;
- MATLAB objects (``timeseries``, ``Simulink.SimulationData.Dataset``,
  ``string``: scipy's ``MatlabOpaque``, v7.3's ``MATLAB_object_decode``) are
  undocumented and no Python reader decodes them: naming one is one error
  line saying how to export it from MATLAB instead (as arrays, or a
  structure with time).

Each time vector is one :class:`~epslog.align.Clock`: signals at different
rates (two rasters, two structures with time) are aligned as MF4 data groups
are.  The file's units are used where it states them (dSPACE ``Unit``); plain
variables and Simulink structures state none, so their mapping gives them.
"""

from __future__ import annotations

from .source import MatSource, describe_mat, open_mat

__all__ = ["MatSource", "describe_mat", "open_mat"]
