# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""The lateral one-hop map at a MuJoCo fixed point under the roll loop's gains (RECORD V Z: a fixed_point_<V>_<Z>*.json
of fixed_point.py, its cell): one hop from the fixed point's apex with its roll, roll rate or lateral speed v_y moved
(2 mrad, 0.02 rad/s, 0.01 m/s; the planar orbit has none of them, so the planar fixed point stays one), for each of
a list of (roll, roll_rate, roll_lean) of ``StrideGains``; the 3 x 3 map of (roll, roll rate, v_y) from apex to apex
and its eigenvalues (the fixed point's own record: 0.15, 0.02, 0.5). All hops one env of a batched ApexHopper."""

import json
import math
import sys
from dataclasses import replace

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton import FLOOR_TABLE
from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
from hopnewton.tools.optimal.floor_table import floor_cell
from studies.optimal.closed_loop import (
    boundary_state,
    controlled_step,
    record_run,
)

rec = json.load(open(sys.argv[1]))
model, gains = record_run(rec)
vx, z = float(sys.argv[2]), float(sys.argv[3])
sol = floor_cell(json.loads(FLOOR_TABLE.read_text()), vx, z)
settings = [(0.15, 0.02, lean) for lean in (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)]
settings += [(0.15, 0.02, 0.3)] + [(0.3, 0.04, lean) for lean in (0.25, 0.3, 0.35, 0.4, 0.5, 1.0, 2.0)]
settings += [(0.6, 0.08, 0.6), (0.6, 0.08, 1.0), (0.6, 0.08, 2.0)]
steps = np.array([0.002, 0.02, 0.01])
q0, qd0 = start_state(model.s_star)
pitch = float(model.s_star[0])
starts = []
for k in range(3):
    q, qd = q0.copy(), qd0.copy()
    if k == 0:  # roll about the body's x after the pitch (ZYX, yaw 0)
        r = steps[0]
        q[3:7] = [
            math.cos(pitch / 2) * math.sin(r / 2),
            math.sin(pitch / 2) * math.cos(r / 2),
            -math.sin(pitch / 2) * math.sin(r / 2),
            math.cos(pitch / 2) * math.cos(r / 2),
        ]
    elif k == 1:
        qd[3] = steps[1]
    else:
        qd[1] = steps[2]
    starts.append((q, qd))
envs = [(g, k) for g in settings for k in range(3)]
hopper = ApexHopper(num_envs=len(envs))
hopper.reset(np.stack([starts[k][0] for _, k in envs]), np.stack([starts[k][1] for _, k in envs]), model.omega0)
fns = [
    controlled_step(sol, model.v_star, model, replace(gains, roll=g[0], roll_rate=g[1], roll_lean=g[2]), hopper)
    for g, _ in envs
]
hops = hopper.hop_batch(fns, 2 * sol.n_ctrl)
print("roll, roll_rate, roll_lean: |eigenvalues| of the lateral map (roll, roll rate, v_y per hop), its columns")
for j, g in enumerate(settings):
    cols = [boundary_state(hops[3 * j + k]["q"], hops[3 * j + k]["qd"])[5:8] / steps[k] for k in range(3)]
    a = np.array(cols).T
    ok = all(hops[3 * j + k]["apex"] for k in range(3))
    ev = np.sort(np.abs(np.linalg.eigvals(a)))[::-1]
    print(f"  {g[0]:g}, {g[1]:g}, {g[2]:g}: {np.round(ev, 3).tolist()} (all apexes {ok}); {np.round(a, 3).tolist()}")
