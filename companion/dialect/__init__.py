"""The project's MAVLink dialect and the one place where pymavlink's global state is set.

``auv_search.xml`` (this folder) includes ``ardupilotmega.xml`` and adds the
sonar, camera and lockstep messages documented in ``docs/dialect.md``;
``auv_search.py`` is the module mavgen generated from it (see
:mod:`companion.dialect.generate`).

pymavlink keeps process-wide state: ``pymavlink.mavutil`` picks MAVLink 1 or 2
from the ``MAVLINK20`` environment variable and its dialect module from
``MAVLINK_DIALECT`` when it is first imported, and every connection it opens
encodes and decodes with the module-global ``mavutil.mavlink``. Importing this
package sets both variables, imports mavutil, and installs the generated
module as that global, so every connection speaks MAVLink 2 with our
messages. Code elsewhere in the project never imports ``pymavlink.mavutil``
itself; it does::

    from companion.dialect import connect, mavlink
    link = connect("udpin:0.0.0.0:14550", source_system=1, source_component=191)
    link.mav.auv_step_done_send(...)
    mavlink.MAVLINK_MSG_ID_AUV_SONAR_SCAN
"""

from __future__ import annotations

import os
from typing import Any

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil  # noqa: E402  (must follow the environment settings)

from companion.dialect import auv_search as mavlink  # noqa: E402

__all__ = ["mavlink", "mavutil", "connect", "DIALECT_NAME", "CONTACTS_PER_FRAME"]

DIALECT_NAME = "auv_search"
#: the most contacts one AUV_SONAR_CONTACTS carries (its arrays' length)
CONTACTS_PER_FRAME: int = max(mavlink.MAVLink_auv_sonar_contacts_message.array_lengths)

mavutil.mavlink = mavlink
mavutil.current_dialect = DIALECT_NAME


def connect(url: str, *, source_system: int, source_component: int, **kwargs: Any) -> Any:
    """Open a pymavlink connection (any connection string) speaking MAVLink 2 with our dialect.

    ``kwargs`` go to ``mavutil.mavlink_connection`` (e.g. ``autoreconnect``).
    Raises ``ValueError`` for an unusable URL or id.
    """
    for name, value in (("source_system", source_system), ("source_component", source_component)):
        if not 1 <= value <= 255:
            raise ValueError(f"{name} must be in 1..255, got {value}")
    try:
        link = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component, **kwargs
        )
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot open MAVLink connection {url!r}: {exc}") from exc
    if link.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - guarded by the import above
        raise RuntimeError("pymavlink is not speaking MAVLink 2")
    return link
