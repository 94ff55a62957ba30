"""Ground-station control of the companion: its parameters, start/pause/abort, live values.

:class:`GroundControl` serves what a ground station (or any MAVLink peer)
addresses to the companion's own component (``(system, 191)``); it never acts
on the vehicle itself — it records what was asked in :attr:`GroundControl.events`,
which the MAVLink backend drains and carries out (:mod:`companion.executive.mavlink`).

**Parameters** (the parameter protocol, every value sent as ``REAL32``; the
table is :data:`~companion.control.tunables.TUNABLES`): ``PARAM_REQUEST_LIST``
(to our component or to component 0, all components) is answered with every
parameter, ``PARAM_REQUEST_READ`` (by name, or by index when the name is
empty) and ``PARAM_SET`` with one ``PARAM_VALUE`` carrying its index and the
count. A set the mission would not accept (out of the field's range, breaking
a cross-field check, not a whole number where one is needed, not finite) is
answered with the *current* value and a STATUSTEXT saying why, and changes
nothing; an unknown name or index is dropped and counted in ``ignored``. An
accepted set calls ``on_tuning`` with the new :class:`~companion.control.tunables.Tuning`.

**Commands** (``COMMAND_LONG`` to our component, each answered with a
``COMMAND_ACK`` from it to the sender):

* ``MAV_CMD_MISSION_START`` — start the search (with ``--wait-start`` the
  companion connects and engages nothing until this comes; without it the
  search has started already and the command is simply accepted);
* ``MAV_CMD_DO_PAUSE_CONTINUE`` — param1 0: pause (the vehicle holds where it
  is, no search steps are taken), 1: continue; refused before the start and
  after an abort;
* ``MAV_CMD_COMPONENT_ARM_DISARM`` with param1 0 — abort: the companion's
  component "disarms", i.e. the search ends for good ("aborted") and the
  vehicle is given the ``--on-exit`` action. MAVLink defines arm/disarm per
  component, so addressed to the companion it stops the companion's work and
  nothing else (the autopilot stays armed, under its own failsafes); the
  flight-termination command would cut the vehicle's motors and return to
  launch is a vehicle mode, neither of which a search abort means. param1 1
  (arm) is refused: starting is ``MAV_CMD_MISSION_START``.

Anything else addressed to us is answered ``MAV_RESULT_UNSUPPORTED``.

**Live values**: :meth:`GroundControl.telemetry` sends ``NAMED_VALUE_FLOAT``
``AUV_COV`` (coverage, 0..1), ``AUV_UNC`` (total uncertainty), ``AUV_FOUND``
(targets confirmed) and ``AUV_SUSP`` (suspects now); the backend calls it
once per vehicle second.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any

from companion.control.tunables import BY_NAME, TUNABLES, Tunable, Tuning
from companion.dialect import mavlink
from companion.link.statustext import send_statustext
from companion.params import ConfigError
from companion.strategies import Searcher

__all__ = ["GroundControl", "START", "PAUSE", "CONTINUE", "ABORT"]

START, PAUSE, CONTINUE, ABORT = "start", "pause", "continue", "abort"


def _name(raw: Any) -> str:
    """A param_id as text (pymavlink gives str or bytes, NUL-padded)."""
    text = raw.decode(errors="replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return text.split("\x00", 1)[0]


class GroundControl:
    """What the ground stations ask of the companion (see the module docstring).

    ``mav``: the link's MAVLink encoder (replies go out on it, routed by their
    target); ``system``/``component``: whose requests are ours (``system`` a
    callable: the system id is adopted from the vehicle); ``wait_start``:
    start only on ``MAV_CMD_MISSION_START``. Attributes: ``started``,
    ``paused``, ``aborted``, ``events`` (to carry out, oldest first),
    ``ignored`` (dropped requests by reason), ``searcher`` (set once there is
    one: the source of :meth:`telemetry`), ``on_tuning``.
    """

    def __init__(self, mav: Any, tuning: Tuning, *, system: Callable[[], int], component: int,
                 wait_start: bool = False) -> None:
        self.mav, self.tuning = mav, tuning
        self.system, self.component = system, component
        self.started, self.paused, self.aborted = not wait_start, False, False
        self.events: list[str] = []
        self.ignored: Counter[str] = Counter()
        self.searcher: Searcher | None = None
        self.on_tuning: Callable[[Tuning], None] | None = None

    @property
    def searching(self) -> bool:
        """Whether search steps may be taken: started, not paused, not aborted."""
        return self.started and not self.paused and not self.aborted

    def handle(self, msg: Any) -> bool:
        """Serve ``msg`` if it is a request to our component; whether it was."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG"):
            return False
        target = (msg.target_system, msg.target_component)
        ours = (self.system(), self.component)
        if target != ours and not (kind == "PARAM_REQUEST_LIST" and target == (ours[0], 0)):
            return False
        if kind == "PARAM_REQUEST_LIST":
            for each in TUNABLES:
                self._send_value(each)
        elif kind == "PARAM_REQUEST_READ":
            name = _name(msg.param_id)
            wanted = BY_NAME.get(name) if name else \
                (TUNABLES[msg.param_index] if 0 <= msg.param_index < len(TUNABLES) else None)
            if wanted is None:
                self.ignored["PARAM_REQUEST_READ:unknown"] += 1
            else:
                self._send_value(wanted)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        else:
            self._command(msg)
        return True

    def _send_value(self, t: Tunable) -> None:
        self.mav.param_value_send(t.name.encode(), self.tuning.value(t),
                                  mavlink.MAV_PARAM_TYPE_REAL32, len(TUNABLES), TUNABLES.index(t))

    def _say(self, text: str, severity: int) -> None:
        send_statustext(self.mav, severity, text)

    def _param_set(self, msg: Any) -> None:
        name = _name(msg.param_id)
        t = BY_NAME.get(name)
        if t is None:
            self.ignored["PARAM_SET:unknown"] += 1
            self._say(f"companion: no parameter {name!r}", mavlink.MAV_SEVERITY_WARNING)
            return
        value = float(msg.param_value)
        try:
            if not math.isfinite(value):
                raise ConfigError(t.name, "", f"must be finite, got {value!r}")
            new = self.tuning.with_value(t, value)
        except ConfigError as exc:
            self._say(f"companion: {name} not set: {exc.message}", mavlink.MAV_SEVERITY_WARNING)
        else:
            self.tuning = new
            if self.on_tuning is not None:
                self.on_tuning(new)
            self._say(f"companion: {name} = {new.value(t):g}", mavlink.MAV_SEVERITY_INFO)
        self._send_value(t)

    def _command(self, msg: Any) -> None:
        cmd, p1 = msg.command, msg.param1
        result, text = mavlink.MAV_RESULT_ACCEPTED, ""
        if cmd == mavlink.MAV_CMD_MISSION_START:
            if self.aborted:
                result, text = mavlink.MAV_RESULT_DENIED, "aborted, cannot start again"
            elif not self.started:
                self.started = True
                self.events.append(START)
                text = "start: search starting"
        elif cmd == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            if p1 not in (0.0, 1.0):
                result, text = mavlink.MAV_RESULT_DENIED, f"pause/continue param1 {p1:g}: 0 or 1"
            elif self.aborted or not self.started:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                text = "aborted" if self.aborted else "not started yet (MISSION_START)"
            elif self.paused != (p1 == 0.0):
                self.paused = p1 == 0.0
                self.events.append(PAUSE if self.paused else CONTINUE)
                text = "paused, vehicle holding" if self.paused else "search continues"
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and p1 == 0.0:
            if not self.aborted:
                self.aborted = True
                self.events.append(ABORT)
                text = "abort: search ending"
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, text = mavlink.MAV_RESULT_DENIED, "arm: use MISSION_START to start"
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            self.ignored["COMMAND_LONG:unsupported"] += 1
        self.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        if text:
            ok = result == mavlink.MAV_RESULT_ACCEPTED
            self._say(f"companion: {text}",
                      mavlink.MAV_SEVERITY_INFO if ok else mavlink.MAV_SEVERITY_WARNING)

    def telemetry(self, time_ms: int) -> None:
        """The live values as NAMED_VALUE_FLOAT stamped ``time_ms`` (nothing before a searcher)."""
        s = self.searcher
        if s is None:
            return
        values = {"AUV_COV": s.maps.coverage, "AUV_UNC": s.maps.total_uncertainty,
                  "AUV_FOUND": len(s.found), "AUV_SUSP": s.tracker.n_suspects}
        for name, value in values.items():
            self.mav.named_value_float_send(time_ms, name.encode(), float(value))
