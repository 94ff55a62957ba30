"""Typed errors of the MAVLink link: what a caller can catch instead of reading printed text."""

from __future__ import annotations

__all__ = ["LinkError", "LinkTimeout", "CommandDenied", "ParamRejected"]


class LinkError(Exception):
    """Base of every link failure."""


class LinkTimeout(LinkError):
    """The expected answer (ACK, PARAM_VALUE, heartbeat, telemetry) did not arrive in time."""


class CommandDenied(LinkError):
    """The vehicle answered a command with a result other than ``MAV_RESULT_ACCEPTED``.

    ``command`` is the MAV_CMD number, ``result`` the MAV_RESULT number.
    """

    def __init__(self, command: int, result: int, what: str) -> None:
        super().__init__(f"{what}: vehicle answered result {result}")
        self.command = command
        self.result = result


class ParamRejected(LinkError):
    """PARAM_SET answered with a PARAM_VALUE that still holds another value."""

    def __init__(self, name: str, wanted: float, actual: float) -> None:
        super().__init__(f"parameter {name}: asked {wanted:g}, vehicle kept {actual:g}")
        self.name = name
        self.wanted = wanted
        self.actual = actual
