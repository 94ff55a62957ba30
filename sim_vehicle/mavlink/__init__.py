"""The software vehicle over MAVLink 2: an ArduSub-like autopilot plus a sonar/camera component.

Plain cores (no sockets): :mod:`.modes`, :mod:`.params`, :mod:`.autopilot`,
:mod:`.noise`, :mod:`.streams`, :mod:`.sensors`, :mod:`.simulation`.
Shells: :mod:`.link` (transport), :mod:`.nodes` (the two components' codecs
and handlers), :mod:`.runner` (main loops). See ``docs/sim_vehicle.md``.
"""
