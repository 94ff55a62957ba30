"""The companion's MAVLink link, split by concern (unlike ``pymavlink.mavutil``).

* :mod:`.transport` — one pymavlink connection, the ``.tlog`` of everything sent and received;
* :mod:`.codec` — dialect messages <-> :mod:`companion.observations` (scans assembled
  from summary + contacts, lost contacts noticed by count; camera verdicts);
* :mod:`.cache` — the latest message per type with its vehicle timestamp;
* :mod:`.commands` — arm, set_mode, set_message_interval, param_set (named arguments,
  mandatory timeout, typed errors) and the streamed setpoint/camera/lockstep messages;
* :mod:`.errors` — :class:`LinkTimeout`, :class:`CommandDenied`, :class:`ParamRejected`.

pymavlink's process-wide state is set only by :mod:`companion.dialect`.
"""

from companion.link.cache import MessageCache, Stamped
from companion.link.codec import AssembledScan, ScanAssembler, verdict_from_msg
from companion.link.commands import POSITION_ONLY, POSITION_VELOCITY, SUB_MODES, Commands
from companion.link.errors import CommandDenied, LinkError, LinkTimeout, ParamRejected
from companion.link.transport import Transport

__all__ = [
    "AssembledScan", "CommandDenied", "Commands", "LinkError", "LinkTimeout", "MessageCache",
    "POSITION_ONLY", "POSITION_VELOCITY", "ParamRejected", "SUB_MODES", "ScanAssembler", "Stamped",
    "Transport",
    "verdict_from_msg",
]
