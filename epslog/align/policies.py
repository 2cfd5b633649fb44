"""What the aligner can be told to do with bad values, without numpy: the fill policies.

The command line builds its ``--fill`` choices, and :class:`~epslog.io.ReadOptions`
checks its values, from these before any array is read.
"""

from __future__ import annotations

#: How NaN or infinite values of a required channel may be filled (``--fill``).
FILL_POLICIES = ("interpolate", "hold")
