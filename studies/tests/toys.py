"""The toy hop the studies' tests run in MuJoCo."""

import numpy as np


def toy_hop():
    """The low in-place hop from the heuristic start (not optimized: its stance pulse is too weak to keep the apex
    height, which sinks by about three units a hop open loop)."""
    from hopnewton.tools.optimal.problem import HopSolution, control_steps, initial_guess, passive_period_s

    z = 0.25
    n = control_steps(passive_period_s(z))
    return HopSolution(0.0, z, n, initial_guess(n, z, 0.0), 1.0, np.zeros(10), 0.0, 0.0, 0, 0.0)
