"""Ground-station control of the companion: its own parameters, start/pause/abort, live values."""

from companion.control.ground import ABORT, CONTINUE, PAUSE, START, GroundControl
from companion.control.tunables import BY_NAME, TUNABLES, LiveParams, Tunable, Tuning, retune

__all__ = ["GroundControl", "START", "PAUSE", "CONTINUE", "ABORT", "TUNABLES", "BY_NAME",
           "LiveParams", "Tunable", "Tuning", "retune"]
