"""Reading logs, the first stage of the pipeline: one module per format, one :class:`~epslog.log.Log` out.

:mod:`.registry` declares every format (its suffixes, magic bytes, reader
and options); :mod:`.read` reads a file into a log (:func:`read_log`) through
the reader its format names, each a :class:`~epslog.io.source.Source`;
:mod:`.info` describes a file (``epslog info``); :mod:`.options` and
:mod:`.mapping` say how to read it.  The names below are imported on first
use, so that the registry and the options load no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    **{name: "read" for name in ("SUFFIXES", "detect_format", "format_of", "log_from_source", "open_source",
                                 "read_log", "read_table")},
    "ReadOptions": "options", "read_options": "options",
    "FORMATS": "registry", "Format": "registry", "suffixes": "registry", "find_format": "registry",
    "describe_file": "info", "LogInfo": "info",
    "BlockReader": "blocks", "ReadWhole": "blocks", "open_blocks": "blocks",
    "ChannelMap": "mapping", "load_mapping": "mapping",
}  # fmt: skip
_ALIASES = {"find_format": "detect_format"}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()}, _ALIASES)
