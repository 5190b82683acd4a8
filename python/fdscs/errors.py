"""The exceptions fdscs raises. Every one is an ``fdscs.Error``; the ones for
bad input are also ``ValueError`` and a missing weights file is also
``FileNotFoundError``, so ordinary ``except`` clauses catch them."""


class Error(Exception):
    """Base class of every fdscs error."""


class InvalidInputError(Error, ValueError):
    """Bad arrays (dtype, shape), mismatched sizes, images too small or over
    the pixel limit, bad option values."""


class WeightsNotFoundError(Error, FileNotFoundError):
    """No weights file at the path given, ``$FDSCS_WEIGHTS`` or the default location."""


class WeightsError(Error):
    """The weights file is not the authors' FDSCS weights (corrupt, wrong tensors)."""


__all__ = ["Error", "InvalidInputError", "WeightsNotFoundError", "WeightsError"]
