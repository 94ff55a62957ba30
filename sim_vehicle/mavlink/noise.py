"""Position-report errors: Gaussian noise, occasional outliers, dropouts.

What the vehicle *reports* is not what it *is*: each position fix is the true
NED position plus N(0, pos_noise^2) per axis; with probability
``outlier_prob`` the error is instead N(0, outlier_size^2) per axis (an
acoustic-positioning multipath jump, say); with probability ``dropout_prob``
there is no fix at all and no position message is sent. Draws come from the
generator passed in, so a seed gives the same reports.
"""

from __future__ import annotations

import numpy as np

from sim_vehicle.mavlink.params import VehicleParams

__all__ = ["position_fix"]


def position_fix(
    true_position: np.ndarray, p: VehicleParams, rng: np.random.Generator
) -> np.ndarray | None:
    """One reported NED position (m) for ``true_position``, or None for a dropout."""
    u = rng.random(2)
    noise = rng.normal(0.0, 1.0, size=3)
    if u[0] < p.dropout_prob:
        return None
    sigma = p.outlier_size if u[1] < p.outlier_prob else p.pos_noise
    return np.asarray(true_position, dtype=float) + sigma * noise
