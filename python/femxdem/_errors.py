"""femxdem's exceptions: one root, :class:`Error`, and a class per kind of failure.

Bad arguments (shapes, values, files that are not what they should be) raise
:class:`InputError`, which is also a :class:`ValueError`. A material point that could not
answer raises a :class:`MaterialError`: a Newton loop cuts the load step back on it
(``recoverable`` is True). Every exception has ``point``: the failing point's index in the
batch, or None.
"""


class Error(Exception):
    """Root of every exception femxdem raises."""

    point = None
    recoverable = False


class InputError(Error, ValueError):
    """An invalid argument or input file; ``field`` names it and ``value`` gives its value."""

    field = None
    value = None


class FileError(Error, OSError):
    """A file could not be read or written."""


class RunError(Error):
    """A runtime failure that a smaller load step would not cure."""


class MaterialError(Error):
    """A material point could not answer; a smaller load step may cure it."""

    recoverable = True


class NotSettledError(MaterialError):
    """An REV did not reach its equilibrium criterion within its step budget."""


class NonFiniteError(MaterialError):
    """A state became non-finite (a blow-up, an inverted cell)."""


class InadmissibleError(MaterialError):
    """An inadmissible deformation gradient (non-finite, or det F <= 0)."""


class InternalError(Error):
    """A bug inside femxdem (a Rust panic, caught at the boundary)."""


__all__ = [
    "Error",
    "InputError",
    "FileError",
    "RunError",
    "MaterialError",
    "NotSettledError",
    "NonFiniteError",
    "InadmissibleError",
    "InternalError",
]
