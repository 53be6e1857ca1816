# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""What the hop's start 0-1 ms past its apex does at a MuJoCo fixed point (RECORD V Z: a fixed_point_<V>_<Z>*.json of
fixed_point.py, its cell): a hop ends in the first millisecond with v_z <= 0, so the next starts with v_z in
(-g 1 ms, 0], which the fixed point (started at v_z = 0) and the linear map do not see. One hop from the fixed point
with the start's v_z from 0 to -0.0098 m/s, the descent input fixed; then for v_z 0, -0.0025, ... -0.0098 m/s the
descent input set to move the arrival back to the fixed point's phase (at 108 ms per m/s, the first part's slope) and
0.12 ms either side, with the feed-forward and reference before the touchdown indexed by the control step (as the
fixed point's gains, without ``StrideGains.apex_time``) and by the time since the apex itself (with it)."""

import json
import sys
from dataclasses import replace

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton import FLOOR_TABLE
from hopnewton.tools.optimal.apex_hops import ApexHopper
from hopnewton.tools.optimal.floor_table import floor_cell
from studies.optimal.closed_loop import DESCENT, OUTPUT_SCALES, record_run
from studies.optimal.fixed_point import evaluate_hops

np.set_printoptions(linewidth=160, precision=2, suppress=True)
rec = json.load(open(sys.argv[1]))
model, gains = record_run(rec)
vx, z = float(sys.argv[2]), float(sys.argv[3])
sol = floor_cell(json.loads(FLOOR_TABLE.read_text()), vx, z)
hopper = ApexHopper(num_envs=40)
ystar = np.r_[model.s_star, vx]
print("outputs - the fixed point's targets [units] (pitch, pitch rate, v_x, z, mean v_x), arrival [ms], descent input")
print("[units], power [W]")
vzs = -np.linspace(0, 0.0098, 10)
r = evaluate_hops(
    hopper,
    sol,
    model,
    replace(gains, apex_time=False),
    [(np.r_[model.s_star, w], model.v_star) for w in vzs],
    model.omega0,
)
print("start v_z [m/s], the descent input fixed:")
for w, o in zip(vzs, r, strict=True):
    print(f"  {w:+.4f}: {(o['y'] - ystar) / OUTPUT_SCALES} {o['arrival_ms']:.3f} {o['power_w']:.4f}")
hd = model.arrival["dv"][DESCENT]
pts, labels = [], []
for w in [0.0, -0.0025, -0.005, -0.0075, -0.0098]:
    shift = 108.0 * w
    for off in np.linspace(-0.12, 0.12, 8):
        v = model.v_star.copy()
        v[DESCENT] += (round(shift) - shift + off) / hd
        pts.append((np.r_[model.s_star, w], v))
        labels.append((w, off))
for apex_time in (False, True):
    r = evaluate_hops(hopper, sol, model, replace(gains, apex_time=apex_time), pts, model.omega0)
    print(f"start v_z [m/s], the arrival aimed at the fixed point's phase + [ms]; apex_time {apex_time}:")
    for (w, off), o, (_, v) in zip(labels, r, pts, strict=True):
        print(
            f"  {w:+.4f} {off:+.3f}: {(o['y'] - ystar) / OUTPUT_SCALES} {o['arrival_ms']:.3f} {v[DESCENT]:.3f} "
            f"{o['power_w']:.4f}"
        )
