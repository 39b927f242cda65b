"""One root error class for the package; each subclass also derives from a stdlib type.

The CLI turns every :class:`UhiSimError` into one line on stderr and exit status 2 (a
:class:`WriteError`, an I/O error part-way through a run: exit status 1).
"""


class UhiSimError(Exception):
    """Root of all errors that uhi-sim reports to a user (bad input, missing GL, ...)."""


class ConfigError(UhiSimError, ValueError):
    """The YAML configuration is invalid; the message names the key."""


class InputFileError(UhiSimError, OSError):
    """An input file (DSM, OBJ, EPW, ...) is missing, unreadable or malformed; the message names it."""


class GLUnavailableError(UhiSimError, RuntimeError):
    """No usable OpenGL 4.3+ context could be created through EGL."""


class OutputError(UhiSimError, OSError):
    """The output folder cannot be written, is locked by another run, or holds incompatible results."""


class WriteError(OutputError):
    """Writing a result failed part-way through a run (disk full, permissions): the CLI gives one line
    naming the file and the reason and exit status 1; finished results are kept."""


class UhiSimWarning(UserWarning):
    """Something a user should know about the run (it still runs): nodata, small faces, tiles, ..."""
