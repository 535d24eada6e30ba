"""An independent, conservative lower bound on ellipse distances by boundary sampling (tests only)."""

import numpy as np


def sampled_pair_distances(E, pairs, samples: int = 720) -> np.ndarray:
    r"""Conservative lower bounds on the distances of ``pairs`` by boundary sampling.

    For each pair, ``samples`` boundary points per ellipse (equal steps of the
    parameter of eq. 2.2).  Every boundary point lies within
    :math:`h = \max(a, b)\,\pi/K` of a sample, so the true distance is at
    least the sampled distance minus :math:`h_1 + h_2`.  0 when a sampled
    point of one ellipse lies in the other (containment or crossing).
    """
    theta = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    out = np.empty(len(pairs))
    for k, (i, j) in enumerate(pairs):
        ei, ej = E[int(i)], E[int(j)]
        pi_ = ei.boundary_points(theta)
        pj_ = ej.boundary_points(theta)
        if ej.contains(pi_).any() or ei.contains(pj_).any():
            out[k] = 0.0
            continue
        d = np.sqrt(((pi_[:, None, :] - pj_[None, :, :]) ** 2).sum(-1)).min()
        h = (ei.bounding_radius + ej.bounding_radius) * np.pi / samples
        out[k] = max(0.0, d - h)
    return out
