# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
import json
import sys

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, bounds, residual_jacobian, to_params
from hopnewton.tools.optimal.tape import HopTape, TapeConfig

d = json.load(open(sys.argv[1]))
n, vx, z = d["n_ctrl"], d["vx_cmd_m_s"], d["z_m"]
x = np.array(d["x"])
tape = HopTape(n, z, vx, TapeConfig())
r, J, pen = residual_jacobian(tape, x)
print("row norms", np.round(np.linalg.norm(J, axis=1), 1))
print("sv", np.round(np.linalg.svd(J, compute_uv=False), 2))


def res(xx):
    tape.evaluate(to_params(xx, n), np.zeros(11))
    return tape.residual.numpy().astype(float) / RESIDUAL_SCALES


d = -np.linalg.pinv(J) @ r
print("|d|", np.linalg.norm(d), "max", np.abs(d).max())
for t in [1e-3, 1e-2, 0.1, 0.3, 1.0]:
    rn = res(np.clip(x + t * d, *np.array(bounds(n)).T))
    print(
        t,
        "pred",
        np.round(r + t * J @ d, 2)[:3],
        "act",
        np.round(rn, 2)[:4],
        "merit",
        round(rn @ rn, 3),
        "vs",
        round(r @ r, 3),
    )
# fd directional
for h in [1e-4, 1e-3]:
    dd = d / np.linalg.norm(d)
    fd = (res(x + h * dd) - res(x - h * dd)) / (2 * h)
    print("fd", h, np.round(fd, 1), "\n J ", np.round(J @ dd, 1))
