# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
import json
import sys
import time

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, to_params, weights
from hopnewton.tools.optimal.tape import HopTape, TapeConfig

d = json.load(open(sys.argv[1]))
n, vx, z = d["n_ctrl"], d["vx_cmd_m_s"], d["z_m"]
x = np.array(d["x"])
tape = HopTape(n, z, vx, TapeConfig())
t0 = time.perf_counter()
tape.evaluate(to_params(x, n), weights(300.0))
o = tape.readout()
print("start", o["energy_j"] / tape.period_s, np.round(o["residual"] / RESIDUAL_SCALES, 2))
import hopnewton.tools.optimal.problem as P

_orig = P.residual_jacobian


def rj(t, xx):
    r, J, pen = _orig(t, xx)
    print("step merit", round(float(r @ r), 4), np.round(r, 2)[:5], flush=True)
    return r, J, pen


P.residual_jacobian = rj
x2, ev, note = P.restore_periodic(tape, x, int(sys.argv[2]), 0.5)
tape.evaluate(to_params(x2, n), weights(300.0))
o = tape.readout()
print(
    "end",
    o["energy_j"] / tape.period_s,
    np.round(o["residual"] / RESIDUAL_SCALES, 2),
    ev,
    note,
    time.perf_counter() - t0,
)
