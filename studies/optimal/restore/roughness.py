# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
import json
import sys

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, to_params
from hopnewton.tools.optimal.tape import HopTape, TapeConfig

d = json.load(open(sys.argv[1]))
n, vx, z = d["n_ctrl"], d["vx_cmd_m_s"], d["z_m"]
x = np.array(d["x"])
tape = HopTape(n, z, vx, TapeConfig())
rng = np.random.default_rng(0)
u = rng.normal(size=len(x))
u /= np.linalg.norm(u)


def res(xx):
    tape.evaluate(to_params(xx, n), np.zeros(11))
    return tape.residual.numpy().astype(float) / RESIDUAL_SCALES


for h in np.linspace(0, 2e-4, 11):
    print(f"{h:.1e}", np.round(res(x + h * u), 3)[:5])
o = tape.readout()
q = o["joint_q"][:, 7]
qd = o["joint_qd"][:, 6]
print("leg q min/max", q.min(), q.max(), "at apex", q[0], q[-1])
