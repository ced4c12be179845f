"""Errors the planner raises for bad input; each message names the problem."""


class RopeCagingError(Exception):
    """Base class: bad input or an impossible request, reported to the user in one line."""


class MeshError(RopeCagingError, ValueError):
    """The mesh cannot be read or made a closed, oriented 2-manifold."""


class InputError(RopeCagingError, ValueError):
    """A point cloud or message is unusable (empty, NaN, missing fields, ...)."""


class ParameterError(RopeCagingError, ValueError):
    """A parameter has a wrong type or is out of range."""
