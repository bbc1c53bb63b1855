"""What the station refuses, each mapped to one HTTP status by app.py."""


class StationError(Exception):
    status = 400


class BadRequest(StationError):
    status = 400


class NotFound(StationError):
    status = 404


class Conflict(StationError):
    """The printer or job is not in a state that allows this (OctoPrint answers 409 too)."""

    status = 409


class UnsupportedFile(StationError):
    status = 415


class Unavailable(StationError):
    """Out of a resource for now (event streams); try again later."""

    status = 503
