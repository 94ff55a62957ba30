"""AUV target search on real-time perception maps: the companion-computer side.

The search core (maps, gain function, planner, filter) is plain numpy with no
I/O; the MAVLink link, main loop and CLI are thin shells around it.
"""

__version__ = "0.1.0"
