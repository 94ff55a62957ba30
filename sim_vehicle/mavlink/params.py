"""The vehicle's parameter set: the simulation's knobs, ArduPilot-style names, range-checked.

Each MAVLink parameter maps onto one field of a table of the vehicle's own
truth: the simulated sonar, motion and camera (:class:`~sim_vehicle.truth.Truth`,
which start from the world file and the mission) or :class:`VehicleParams`
(the position-report errors, the setpoint-loss failsafe and the habits of
ArduSub a companion meets: the late position estimate, waypoint legs flown
from rest, the sensor link's latency). None of them
changes what the companion believes: setting ``SIM_SONAR_PD`` makes the
simulated sonar worse, not the companion's map more pessimistic. A
``PARAM_SET`` is checked twice: against the parameter's own range below, and
by re-validating the whole table it changes; a rejected value leaves the
store unchanged and :meth:`ParamStore.set` returns the reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.dialect import CONTACTS_PER_FRAME
from companion.params import ConfigError, param, validate
from sim_vehicle.truth import Truth

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["ARDUSUB_EKF_DELAY", "ARDUSUB_WP_ACCEL", "VehicleParams", "ParamSpec", "PARAMS",
           "ParamStore", "ParamRejected"]


#: m/s^2: the SIM_WP_ACCEL that makes 1 Hz position-only targets 2 m apart crawl at 0.3 m/s,
#: as ArduSub does (each 1 s leg from rest covers a/2 = 0.3 m). Not the default: see VehicleParams.
ARDUSUB_WP_ACCEL = 0.6
#: s after boot at which ArduSub's EKF uses GPS and GUIDED becomes possible (measured, SITL)
ARDUSUB_EKF_DELAY = 41.0


@dataclass(frozen=True)
class VehicleParams:
    """What the vehicle adds to its truth: report errors, failsafe, ArduSub's habits.

    ``wp_accel`` defaults to ArduSub's habit (:data:`ARDUSUB_WP_ACCEL`): a
    companion that streams bare position targets is visibly slow, as on the
    real vehicle (the project's companion sends velocity feed-forward and is
    not affected). ``ekf_delay`` defaults to 0 (ArduSub shows
    :data:`ARDUSUB_EKF_DELAY`), so a mission starts at once unless a test or a
    user asks for the wait.
    """

    pos_noise: float = param(0.5, units="m", lo=0.0, doc="1-sigma noise per axis of position reports")
    outlier_prob: float = param(0.01, lo=0.0, hi=1.0, doc="probability a position report is an outlier")
    outlier_size: float = param(20.0, units="m", lo=0.0, doc="1-sigma per axis of an outlier's error")
    dropout_prob: float = param(0.02, lo=0.0, hi=1.0, doc="probability a position report is not sent")
    setpoint_loss_timeout: float = param(
        3.0, units="s", lo=0.0, lo_open=True, doc="GUIDED holds position after this long without setpoints",
    )
    ekf_delay: float = param(
        0.0, units="s", lo=0.0, doc="vehicle time after boot before a position estimate exists",
    )
    wp_accel: float = param(
        ARDUSUB_WP_ACCEL, units="m/s^2", lo=0.0,
        doc="acceleration of a position-only leg from rest, as ArduSub (0: no ramp)",
    )
    sensor_latency: float = param(0.0, units="s", lo=0.0, doc="delay of every sensor frame")
    sensor_jitter: float = param(0.0, units="s", lo=0.0, doc="uniform extra delay per sensor frame")
    contacts_per_frame: float = param(
        float(CONTACTS_PER_FRAME), lo=1.0, hi=float(CONTACTS_PER_FRAME),
        doc="sonar contacts per frame: 1 sends an AUV_SONAR_CONTACT each, more sends them in "
            "AUV_SONAR_CONTACTS of up to that many",
    )


@dataclass(frozen=True)
class ParamSpec:
    """One MAVLink parameter: ``name`` (<= 16 chars) is ``table.field`` times ``scale`` (an
    ArduPilot name in its own units, e.g. cm/s), with a range and units (the parameter's)."""

    name: str
    table: str
    field: str
    lo: float
    hi: float
    units: str
    doc: str
    scale: float = 1.0


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("SIM_SPEED", "motion", "speed", 0.1, 10.0, "m/s", "top speed through the water"),
    ParamSpec("WPNAV_SPEED", "motion", "speed", 10.0, 1000.0, "cm/s",
              "ArduSub's horizontal speed limit in GUIDED: the top speed, as ArduSub names it "
              "(a companion reads it to plan at a speed the vehicle flies)", scale=100.0),
    ParamSpec("SIM_TURN_MAX", "motion", "direct_turn", 1.0, 180.0, "deg",
              "largest direct turn per step (Eq. 29); sets the yaw-rate limit"),
    ParamSpec("SIM_CLIMB_MAX", "motion", "max_climb", 0.0, 90.0, "deg", "largest climb angle"),
    ParamSpec("SIM_SONAR_RNG", "sonar", "range", 1.0, 1000.0, "m", "sonar detection radius R"),
    ParamSpec("SIM_SONAR_PD", "sonar", "pd", 0.0, 1.0, "", "sonar detection probability pd"),
    ParamSpec("SIM_SONAR_PF", "sonar", "pf", 0.0, 1.0, "", "false contacts per cell in view pf"),
    ParamSpec("SIM_CAM_RANGE", "camera", "range", 0.1, 100.0, "m", "camera confirmation range"),
    ParamSpec("SIM_POS_NOISE", "vehicle", "pos_noise", 0.0, 100.0, "m", "position report noise"),
    ParamSpec("SIM_POS_OUTL_P", "vehicle", "outlier_prob", 0.0, 1.0, "", "outlier probability"),
    ParamSpec("SIM_POS_OUTL_M", "vehicle", "outlier_size", 0.0, 1000.0, "m", "outlier error size"),
    ParamSpec("SIM_POS_DROP_P", "vehicle", "dropout_prob", 0.0, 1.0, "", "dropout probability"),
    ParamSpec("SIM_SP_LOSS_T", "vehicle", "setpoint_loss_timeout", 0.1, 3600.0, "s",
              "setpoint-loss failsafe timeout"),
    ParamSpec("SIM_EKF_DELAY", "vehicle", "ekf_delay", 0.0, 3600.0, "s",
              "no position estimate (no position messages, GUIDED refused) before this"),
    ParamSpec("SIM_WP_ACCEL", "vehicle", "wp_accel", 0.0, 10.0, "m/s^2",
              "position-only targets start a leg from rest at this acceleration; 0 = off"),
    ParamSpec("SIM_SNS_LAT", "vehicle", "sensor_latency", 0.0, 60.0, "s", "sensor frame latency"),
    ParamSpec("SIM_SNS_JIT", "vehicle", "sensor_jitter", 0.0, 60.0, "s",
              "sensor frame jitter (uniform extra delay)"),
    ParamSpec("SIM_SNS_BATCH", "vehicle", "contacts_per_frame", 1.0, float(CONTACTS_PER_FRAME), "",
              "sonar contacts per frame (1: AUV_SONAR_CONTACT each; more: AUV_SONAR_CONTACTS)"),
)


class ParamRejected(ValueError):
    """A PARAM_SET that the store refused; ``str()`` says why in one line."""


class ParamStore:
    """The parameter set over the truth and vehicle tables; ``truth`` and ``vehicle`` are current.

    Index order (PARAM_VALUE ``param_index``) is the order of :data:`PARAMS`.
    """

    def __init__(self, truth: Truth, vehicle: VehicleParams | None = None) -> None:
        self.truth = truth
        self.vehicle = vehicle or VehicleParams()
        self._by_name = {p.name: p for p in PARAMS}
        for p in PARAMS:
            value = self.get(p.name)
            if not p.lo <= value <= p.hi:
                raise ValueError(f"{p.name} = {value} from the world or mission is outside "
                                 f"[{p.lo}, {p.hi}]")

    def __len__(self) -> int:
        return len(PARAMS)

    def names(self) -> list[str]:
        """All parameter names in index order."""
        return [p.name for p in PARAMS]

    def index(self, name: str) -> int:
        """Index of ``name``; KeyError when unknown."""
        return self.names().index(self.spec(name).name)

    def spec(self, name: str) -> ParamSpec:
        """The declaration of ``name``; KeyError when unknown."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def _table(self, table: str) -> DataclassInstance:
        return self.vehicle if table == "vehicle" else getattr(self.truth, table)

    def get(self, name: str) -> float:
        """Current value of ``name``."""
        p = self.spec(name)
        return float(getattr(self._table(p.table), p.field)) * p.scale

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` and return the new value; ParamRejected leaves all unchanged."""
        p = self.spec(name)
        if not (math.isfinite(value) and p.lo <= value <= p.hi):
            raise ParamRejected(f"{name} {value:g} rejected: must be in [{p.lo:g}, {p.hi:g}] {p.units}")
        table = self._table(p.table)
        try:
            new = validate(dataclasses.replace(table, **{p.field: float(value) / p.scale}), name)
        except ConfigError as exc:
            raise ParamRejected(f"{name} {value:g} rejected: {exc.message}") from None
        if p.table == "vehicle":
            self.vehicle = new
        else:
            self.truth = dataclasses.replace(self.truth, **{p.table: new})
        return self.get(name)
