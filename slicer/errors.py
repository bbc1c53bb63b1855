"""Errors the slicer raises for bad input; each message is one line a user can act on."""


class SliceError(ValueError):
    """The input cannot be sliced as asked (broken mesh, part too big, bad option)."""


class MeshError(SliceError):
    """The STL file is unreadable or describes no printable solid."""
