"""The bundled software vehicle: world, kinematics (Eq. 2), sonar (Eq. 3), camera.

The models here import no networking; ``sim_vehicle.mavlink`` wraps them into an
ArduSub-like vehicle speaking MAVLink 2.
"""
