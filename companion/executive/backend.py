"""The executive's view of a vehicle: a small backend interface and the messages across it.

Following ArduPilot's front-end/back-end split, the mission executive
(:mod:`companion.executive.executive`) talks to the vehicle only through
:class:`Backend`, whatever is behind it: the MAVLink link to an autopilot
and a sonar (:mod:`companion.executive.mavlink`), or the simulator's models
in-process (the harness). The interface has five parts:

* **clock** — every :class:`Observation` and :class:`Stale` carries the
  vehicle's time (s); the executive has no clock of its own;
* **pose and scan source** — :meth:`Backend.next_observation` gives the next
  step's sonar scan with the position the planner plans from and the vehicle's
  reported heading;
* **camera** — :meth:`Backend.request_camera`; the verdict comes back with a
  later observation;
* **setpoint sink** — :meth:`Backend.send_setpoint`, :meth:`Backend.hold`,
  :meth:`Backend.skip_step` and :meth:`Backend.finish`;
* **operator** — :meth:`Backend.say` (STATUSTEXT over MAVLink).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np

from companion.decision.gain import DecisionRecord
from companion.observations import Scan, Verdict

__all__ = ["Severity", "Observation", "Stale", "Backend", "MissionAborted"]


class Severity(IntEnum):
    """How much a message matters (MAVLink's MAV_SEVERITY numbers)."""

    CRITICAL = 2
    WARNING = 4
    INFO = 6


class MissionAborted(Exception):
    """Raised by :meth:`Backend.next_observation` when the operator aborted the mission."""


@dataclass(frozen=True)
class Observation:
    """One step's input.

    ``time``: vehicle time of the scan (s); ``position``: NED m the planner plans
    from; ``scan``: the sonar scan, None when it arrived incomplete (the map
    must not read a lost contact as "nothing there"); ``verdict``: the camera's
    answer to an earlier request, if one came; ``yaw``: reported heading (rad,
    from north towards east), None if unknown; ``engaged``: the vehicle flies
    our setpoints (GUIDED and armed) — when False a pilot has it and the
    search pauses; ``earlier``: the scans (None: incomplete) that were waiting
    behind this one, oldest first — a companion that fell behind real time
    folds them into the maps without a step of their own and plans from this,
    the newest, only.
    """

    time: float
    position: np.ndarray
    scan: Scan | None
    verdict: Verdict | None = None
    yaw: float | None = None
    engaged: bool = True
    earlier: tuple[Scan | None, ...] = ()


@dataclass(frozen=True)
class Stale:
    """No usable scan or position for ``age`` vehicle seconds (``what``: "scan" or "position")."""

    time: float
    what: str
    age: float


class Backend(Protocol):
    """What the executive needs of a vehicle (see the module docstring). Times are vehicle s."""

    def next_observation(self, stale_after: float) -> Observation | Stale | None:
        """The next step, or :class:`Stale` when nothing usable came for ``stale_after`` s.

        Returns Stale at most once per vehicle second while it lasts, and None
        when the backend itself ended the mission (a simulator that knows every
        target was found); raises :class:`MissionAborted` when the operator
        aborted it (a ground station's command).
        """
        ...

    def request_camera(self, position: np.ndarray, time: float) -> None:
        """Ask the camera to look at NED ``position`` (m)."""
        ...

    def send_setpoint(self, position: np.ndarray, time: float) -> None:
        """The step's answer: fly to NED ``position`` (m)."""
        ...

    def hold(self, time: float) -> None:
        """Hold where the vehicle is best known to be (the watchdog's setpoint)."""
        ...

    def skip_step(self, time: float) -> None:
        """Answer a step the search did not take (the vehicle is not engaged)."""
        ...

    def finish(self, end: str, setpoint: np.ndarray | None, time: float, action: str) -> None:
        """The mission ended (``end``: "done" or "max_steps"); ``action``: "hold" or "surface"."""
        ...

    def say(self, text: str, severity: Severity) -> None:
        """Tell the operator."""
        ...

    def explain(self, decision: DecisionRecord, time: float) -> None:
        """A gain decision taken at this step (vehicle time ``time``, s): for the log and review."""
        ...
