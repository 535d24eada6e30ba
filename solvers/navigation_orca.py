"""ORCA (RVO2, through the ``pyrvo`` package of the ``peers`` extra) on the same instances.

ORCA plans for discs: each agent is its bounding circle (radius ``max(a, b)``)
inflated by ``d_safe / 2``, so that a run of ORCA without overlap of those
discs keeps every pair ``d_safe`` apart.  The preferred velocity is the
filters' nominal, the saturated proportional law towards the goal.  Headings
do not change (ORCA has no rotation).  References: J. van den Berg, S. J.
Guy, M. Lin and D. Manocha, "Reciprocal n-body collision avoidance",
Robotics Research (2011) 3-19.
"""

import math

import numpy as np

from optformation.navigation import DEFAULT_GAIN, SkipInstance

TASK = "navigation"
NAME = "ORCA (RVO2 via pyrvo)"
ROLE = "peer"

#: ORCA's usual settings: neighbours within 10 radii, 10 of them, a 2 s horizon
NEIGHBOUR_DIST = 10.0
MAX_NEIGHBOURS = 10
TIME_HORIZON = 2.0


def solve(instance):
    try:
        import pyrvo
    except ImportError:
        raise SkipInstance("pyrvo is not installed (pip install -e \".[peers]\")") from None
    E = instance["agents"]
    goals = np.asarray(instance["goals"], dtype=float)
    n = len(E)
    dt, v_max, tol = instance["dt"], instance["v_max"], instance["arrival_tol"]
    radius = np.maximum(np.asarray(E.a), np.asarray(E.b)) + 0.5 * instance["d_safe"]
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(float(dt))
    rmax = float(radius.max())
    sim.set_agent_defaults(NEIGHBOUR_DIST * rmax, MAX_NEIGHBOURS, TIME_HORIZON, TIME_HORIZON, rmax, float(v_max))
    for k in range(n):
        a = sim.add_agent(tuple(map(float, E.centers[k])))
        sim.set_agent_radius(a, float(radius[k]))
    steps = max(1, int(math.ceil(instance["max_time"] / dt - 1e-9)))
    rng = np.random.default_rng(0)
    pos = [np.array(E.centers, dtype=float)]
    p = pos[0]
    for _ in range(steps):
        d = goals - p
        dist = np.hypot(d[:, 0], d[:, 1])
        if dist.max() <= tol:
            break
        v = DEFAULT_GAIN * d
        sp = np.hypot(v[:, 0], v[:, 1])
        v *= np.minimum(1.0, v_max / np.maximum(sp, 1e-300))[:, None]
        # as RVO2's own examples do: perturb a little, against deadlocks of perfect symmetry
        ang = rng.uniform(0.0, 2.0 * math.pi, n)
        v += 1e-4 * rng.uniform(0.0, 1.0, n)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        for k in range(n):
            sim.set_agent_pref_velocity(k, (float(v[k, 0]), float(v[k, 1])))
        sim.do_step()
        p = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)], dtype=float)
        pos.append(p)
    positions = np.array(pos)
    headings = np.broadcast_to(np.asarray(E.headings, dtype=float), positions.shape[:2]).copy()
    return positions, headings
