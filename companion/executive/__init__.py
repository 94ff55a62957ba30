"""The mission executive and its backends (see :mod:`.executive` and :mod:`.backend`).

One state machine (:class:`MissionExecutive`) turns a vehicle's scans into
setpoints; a :class:`Backend` is the vehicle it talks to. This package holds
the interface and the MAVLink backend; the simulator's in-process backend
lives in the harness (it needs the simulator, which the companion never
imports).
"""

from companion.executive.backend import Backend, Observation, Severity, Stale
from companion.executive.executive import (
    ON_DONE,
    UNCERTAINTY_EVERY,
    MissionExecutive,
    MissionRecord,
    StepRecord,
)
from companion.executive.mavlink import CompanionOptions, MavlinkBackend

__all__ = ["Backend", "Observation", "Severity", "Stale", "ON_DONE", "UNCERTAINTY_EVERY",
           "MissionExecutive", "MissionRecord", "StepRecord", "CompanionOptions", "MavlinkBackend"]
