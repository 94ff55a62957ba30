"""A mission's events, from its log, in the order they happened: the list and the plot markers.

An event is a vehicle mode or arming change, a ``STATUSTEXT`` (its severity by
name: ``WARNING``, not ``[4]``) or a camera look with its verdict. Status
texts are sorted into kinds by their words, the vehicle's own report being
the only record of what it did:

* ``failsafe``: a text mentioning a failsafe, or the software vehicle's
  ``setpoint lost ...: holding position``;
* ``area exit``: ``LEFT THE AREA`` (the software vehicle) or a fence breach;
* ``collision``: ``COLLISION``;
* ``text``: every other status text.

A confirming camera look is a ``confirmed`` event; one that found nothing, was
out of range or got no answer is a ``camera`` event. Counts by kind go in the
review's headline (:func:`kind_counts`), so the table and the list tell the
same story.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass

import numpy as np

from companion.dialect import mavlink
from companion.review.tlog import MissionLog

__all__ = ["Event", "KINDS", "events", "kind_counts", "severity_name"]

#: event kinds, in the order the page's legends list them
KINDS = ("mode", "failsafe", "area exit", "collision", "confirmed", "camera", "text")

_TEXT_KINDS = (
    ("failsafe", re.compile(r"failsafe|setpoint lost", re.IGNORECASE)),
    ("area exit", re.compile(r"left the area|fence breach", re.IGNORECASE)),
    ("collision", re.compile(r"collision", re.IGNORECASE)),
)


@dataclass(frozen=True)
class Event:
    """What happened at vehicle time ``time`` (s): its ``kind`` (one of :data:`KINDS`) and text."""

    time: float
    kind: str
    text: str


def severity_name(severity: int) -> str:
    """``MAV_SEVERITY`` value -> its name without the prefix (``6`` -> ``INFO``)."""
    entry = mavlink.enums["MAV_SEVERITY"].get(severity)
    if entry is None or not entry.name.startswith("MAV_SEVERITY_"):
        return f"severity {severity}"
    return entry.name.removeprefix("MAV_SEVERITY_")


def _text_kind(text: str) -> str:
    return next((kind for kind, pattern in _TEXT_KINDS if pattern.search(text)), "text")


def events(log: MissionLog) -> list[Event]:
    """Every event of ``log`` (see the module notes), by time (ties in the order read)."""
    ev = [Event(t, "mode", f"mode {m}, {'armed' if a else 'disarmed'}") for t, m, a in log.modes]
    ev += [Event(t.time, _text_kind(t.text),
                 f"{severity_name(t.severity)}: {t.text} (component {t.component})")
           for t in log.texts]
    for lk in log.looks:
        kind = "confirmed" if lk.result == "confirmed" else "camera"
        where = lk.judged if lk.judged is not None else lk.position
        ev.append(Event(lk.time, kind, f"camera look #{lk.request_id} at "
                                       f"{np.round(where, 1).tolist()}: {lk.result or 'no answer'}"))
    return sorted(ev, key=lambda e: e.time)


def kind_counts(evs: list[Event]) -> Counter:
    """How many events of each kind."""
    return Counter(e.kind for e in evs)
