"""ArduSub's flight modes: the custom_mode numbers of its HEARTBEAT, and what the sim does in each.

Numbers are ArduSub's ``Mode::Number`` (the same table pymavlink's
``mavutil.mode_mapping_sub`` and MAVProxy use to name a Sub's mode).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["SubMode", "SIMULATED_MODES", "HOLDING_MODES"]


class SubMode(IntEnum):
    """ArduSub custom_mode numbers."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    CIRCLE = 7
    SURFACE = 9
    POSHOLD = 16
    MANUAL = 19


#: Modes the software vehicle flies. With no pilot input (there is no joystick)
#: MANUAL, STABILIZE and ACRO leave the vehicle where it is, like the
#: position-holding modes; GUIDED follows setpoints; SURFACE climbs to z = 0.
SIMULATED_MODES = frozenset(
    {SubMode.MANUAL, SubMode.STABILIZE, SubMode.ACRO, SubMode.ALT_HOLD, SubMode.POSHOLD,
     SubMode.GUIDED, SubMode.SURFACE}
)

#: Modes in which the armed vehicle simply holds its position.
HOLDING_MODES = SIMULATED_MODES - {SubMode.GUIDED, SubMode.SURFACE}
