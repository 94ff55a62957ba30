"""What the autopilot forwards between its links, after ArduPilot's MAVLink routing.

A plain core: :meth:`Router.forward` learns from each message heard which
system/component is behind which link and says to which other links the
message goes on, unchanged. The rules are ArduPilot's (its
``MAVLink_routing``), which a companion talking to ArduSub over two ports meets:

* a HEARTBEAT goes to every other link, except those on which its sender has
  been heard (it speaks there itself);
* any other broadcast (no target field, or target system 0) goes to every other
  link on which someone has been heard;
* a message for another system goes to the links on which that system has been
  heard; one for a component of our own system to the links on which that
  component has been heard (any component of ours for target component 0);
* a message for the autopilot itself (our system and component) goes nowhere;
* a message ArduSub cannot decode goes nowhere. ArduSub is built with the
  standard ``ardupilotmega`` dialect: a frame of another id (this project's
  ``AUV_*`` messages) fails its CRC check and is dropped, so a sensor behind
  ArduSub is not heard on the other port (:data:`ARDUSUB_MESSAGES`).

Differences: no message is ever forwarded to a link on which its sender has
been heard (ArduPilot applies this to heartbeats only; here it also keeps two
routers on parallel links from bouncing a frame between them), and the route
table has no size limit.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega

__all__ = ["ARDUSUB_MESSAGES", "Router"]

#: ids of the messages ArduSub can decode (and so forward): the ardupilotmega dialect's
ARDUSUB_MESSAGES = frozenset(ardupilotmega.mavlink_map)


class Router:
    """Routes between ``links`` links for the autopilot (``sysid``, ``component``).

    ``routes``: for each (system, component) heard, the links it was heard on.
    """

    def __init__(self, sysid: int, component: int, links: int) -> None:
        self.sysid = sysid
        self.component = component
        self.links = links
        self.routes: dict[tuple[int, int], set[int]] = {}

    def forward(self, msg: Any, arrived: int) -> list[int]:
        """Learn where ``msg`` came from (link ``arrived``); the links it is forwarded to."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        self.routes.setdefault(source, set()).add(arrived)
        if msg.get_msgId() not in ARDUSUB_MESSAGES:
            return []
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if msg.get_type() == "HEARTBEAT":
            out = set(range(self.links))
        elif system == 0:
            out = set().union(*self.routes.values())
        elif system == self.sysid and component == self.component:
            out = set()
        else:
            out = {i for (s, c), seen in self.routes.items() if s == system
                   and (component in (0, c) or system != self.sysid) for i in seen}
        return sorted(out - self.routes[source] - {arrived})
