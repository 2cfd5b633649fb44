"""epslog's version, which reports and outputs record (the package's metadata says the same)."""

__version__ = "0.1.0"
