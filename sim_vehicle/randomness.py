"""Random streams of one simulated mission, shared by the batch runner and the MAVLink vehicle.

``SeedSequence(seed).spawn(3)`` gives independent generators for (world draw,
sonar, position reports), in that order, so that the same seed draws the same
targets and the same sonar noise whichever way the mission is driven, and
changing telemetry rates never changes the sonar's draws. A fourth child of
the same seed, :func:`link_rng`, draws the sensor link's jitter, so turning
the jitter on changes none of the other three.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rng_streams", "link_rng"]


def rng_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Generators for (world draw, sonar, position reports) from one ``seed``."""
    a, b, c = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    return a, b, c


def link_rng(seed: int) -> np.random.Generator:
    """The generator of the sensor link's delays: the fourth child of ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[3])
