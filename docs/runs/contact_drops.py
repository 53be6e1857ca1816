"""Unpowered vertical drops of the hopper from 0.35 m at -1, -2 and -3 m/s, one env per contact damping ratio, for each
contact time constant given (seconds): the highest body COM after the touchdown (docs/MODEL.md §4).

    python docs/runs/contact_drops.py 0.002 0.003 0.004
"""

import sys

import newton
import numpy as np
import warp as wp

from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv

zetas = [0.2, 0.25, 0.3, 0.33, 0.36, 0.5, 0.7, 1.0]


def drop(tc, v0, z0=0.35, steps=200):
    n = len(zetas)
    cfg = EnvConfig(num_envs=n, seed=0)
    cfg.randomization.enabled = False
    env = HopEnv(cfg)
    env.set_physical_parameters(np.ones(n), np.asarray(zetas, np.float32))
    m = env.sim.model
    sr = m.mujoco.solref.numpy()
    a = np.flatnonzero(sr[:, 0] > 0)
    sr[a, 0] = tc
    m.mujoco.solref.assign(sr)
    env.sim.solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)
    q = np.tile(np.array([0, 0, z0, 0, 0, 0, 1, 0], np.float32), (n, 1))
    qd = np.tile(np.array([0, 0, v0, 0, 0, 0, 0], np.float32), (n, 1))
    env.sim.reset(wp.array(np.ones(n, bool), dtype=wp.bool), wp.array(q, dtype=float), wp.array(qd, dtype=float))
    env.sim.rotor_thrust_n.zero_()
    body = np.zeros(n)
    pen = np.zeros(n)
    touched = np.zeros(n, bool)
    st = np.zeros(n)
    for _ in range(steps):
        env.sim.step()
        c = env.sim.contact.numpy() == 1
        touched |= c
        st += c
        body = np.maximum(body, np.where(touched, env.sim.pos_w.numpy()[:, 2], 0))
        pen = np.maximum(pen, -(env.sim.foot_height.numpy()))
    return body, pen, st


for tc in [float(x) for x in sys.argv[1:]]:
    for v0 in (-1.0, -2.0, -3.0):
        e0 = 0.35 + v0 * v0 / (2 * 9.81)
        b, p, st = drop(tc, v0)
        print(
            f"tc {tc * 1e3:.1f} ms v0 {v0}: E0 {e0:.3f} | "
            + " ".join(f"{z}:{bb:.3f}" for z, bb in zip(zetas, b, strict=True))
            + f" | max pen(1.0) {p[-1] * 1e3:.1f} mm, contact steps(1.0) {st[-1]:.0f}"
        )
