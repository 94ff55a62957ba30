"""The shunting equation of the attraction and revisit maps (Li et al. 2021, Eq. 21).

Eq. 21 (Grossberg's shunting neuron, one neuron per cell):

    du_k/dt = -A u_k + (B - u_k) ([I_k]^+ + sum_{0 < |kl| <= sqrt3} w_kl [u_l]^+)

summed over the 26 neighbours l of cell k (distances 1, sqrt2, sqrt3 cells).

Neighbour weights (our reading; literal weights make Eq. 21 saturate)
---------------------------------------------------------------------
The paper prints "w_kl = 0 and 1" and a constant mu with no formula. Taken
literally (w = 1) the 26 weights sum to 26: near u = 0 the network grows at
rate ``B * 26 - A > 0`` and every cell saturates close to ``B`` whether or
not any input remains. We use inverse-distance weights normalised to mu:

    w_kl = mu * (1/|kl|) / sum_l (1/|kl|),   sum_l 1/|kl| = 6 + 12/sqrt2 + 8/sqrt3 = 19.10

so the 26 weights sum to mu and nearer neighbours count more (the paper's
"takes the distance between grids into consideration"). Linearised about
u = 0 without input, a uniform field then changes at rate ``B mu - A``:

* revisit constants A = 0.2, B = 1, mu = 0.1: ``B mu - A = -0.1`` per step, the
  network is stable and pheromone fades with time constant 10 steps once its
  input stops;
* attraction constants A = 0.01, B = 3, mu = 0.15: ``B mu - A = +0.44``, the
  steady state is a plateau near ``B - A/mu = 2.93``; the gradient exists only
  in the transient, which :mod:`companion.maps.attraction` uses.

Integration: explicit Euler, ``u += dt * du/dt``. Cells outside the array
are not neurons (zero padding). It is stable for ``dt (A + P) < 2`` and
monotone for ``dt (A + P) <= 1`` at every cell, ``P = [I]^+ + sum w [u]^+``;
with dt = 1 step a revisit release (``P ~ 1.1``) gives one damped overshoot.
"""

from __future__ import annotations

import numpy as np

from companion import kernels
from companion.geometry import NEIGHBOUR_OFFSETS

__all__ = ["NEIGHBOUR_DISTANCES", "neighbour_weights", "neighbour_sum", "shunting_step",
           "shunting_steps"]

#: |kl| in cells for each offset of NEIGHBOUR_OFFSETS: 1, sqrt2 or sqrt3.
NEIGHBOUR_DISTANCES: np.ndarray = np.sqrt((NEIGHBOUR_OFFSETS**2).sum(axis=1))


def neighbour_weights(mu: float) -> np.ndarray:
    """The 26 weights ``w_kl = mu (1/|kl|) / sum(1/|kl|)`` (module doc); they sum to mu."""
    if not mu >= 0:
        raise ValueError(f"mu must be >= 0, got {mu}")
    inv = 1.0 / NEIGHBOUR_DISTANCES
    return mu * inv / inv.sum()


def neighbour_sum(u: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum_l w_kl [u_l]^+`` of Eq. 21 for every cell of the 3-D array ``u`` (zero padding)."""
    pos = np.pad(np.maximum(u, 0.0), 1)
    m, n, k = u.shape
    out = np.zeros(u.shape)
    for (dm, dn, dk), w in zip(NEIGHBOUR_OFFSETS, weights, strict=True):
        out += w * pos[1 + dm:1 + dm + m, 1 + dn:1 + dn + n, 1 + dk:1 + dk + k]
    return out


def shunting_step(
    u: np.ndarray,
    inputs: np.ndarray | float,
    A: float,
    B: float,
    mu: float,
    dt: float,
    clamp_mask: np.ndarray | None = None,
    clamp_value: float | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """One explicit-Euler step of Eq. 21 on a 3-D array; returns the new array.

    ``inputs`` are the external inputs ``I_k`` (array broadcastable to ``u``,
    or a scalar). Where ``clamp_mask`` is true the result is set to
    ``clamp_value`` (an activated attraction source). ``weights`` (26, in
    NEIGHBOUR_OFFSETS order) overrides :func:`neighbour_weights` of ``mu``,
    e.g. the paper's literal ``w = 1``. Raises ValueError on bad input.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim != 3 or not np.all(np.isfinite(u)):
        raise ValueError("u must be a finite 3-D array")
    if not (A >= 0 and B > 0 and dt > 0):
        raise ValueError(f"need A >= 0, B > 0, dt > 0, got A={A}, B={B}, dt={dt}")
    w = neighbour_weights(mu) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(NEIGHBOUR_OFFSETS),):
        raise ValueError("weights must hold one value per neighbour offset (26)")
    drive = np.broadcast_to(np.maximum(np.asarray(inputs, dtype=float), 0.0), u.shape)
    # Eq. 21: [I_k]^+ + sum_l w_kl [u_l]^+
    P = drive + neighbour_sum(u, w)
    # Eq. 21: du/dt = -A u + (B - u) P, explicit Euler
    out = u + dt * (-A * u + (B - u) * P)
    if clamp_mask is not None:
        if clamp_value is None or np.shape(clamp_mask) != u.shape:
            raise ValueError("clamp_mask needs u's shape and a clamp_value")
        out[np.asarray(clamp_mask, dtype=bool)] = clamp_value
    return out


def shunting_steps(u: np.ndarray, inputs: np.ndarray, A: float, B: float, mu: float, dt: float,
                   n: int) -> np.ndarray:
    """``n`` steps of :func:`shunting_step` with the same ``inputs`` (no clamp); the new array.

    With the compiled kernels the ``n`` steps run in one call (the same
    operations per cell in the same order: the same values). Raises ValueError
    as :func:`shunting_step` does.
    """
    kern = kernels.compiled()
    if kern is None or n < 1:
        for _ in range(n):
            u = shunting_step(u, inputs, A, B, mu, dt)
        return u
    u = np.asarray(u, dtype=float)
    drive = np.broadcast_to(np.asarray(inputs, dtype=float), u.shape)
    if u.ndim != 3 or not (A >= 0 and B > 0 and dt > 0):
        return shunting_step(u, inputs, A, B, mu, dt)  # its ValueError
    code, out = kern.shunting_steps(u, np.ascontiguousarray(drive), neighbour_weights(mu),
                                    NEIGHBOUR_OFFSETS, float(A), float(B), float(dt), int(n))
    if code:
        raise ValueError("u must be a finite 3-D array")
    return out  # type: ignore[no-any-return]
