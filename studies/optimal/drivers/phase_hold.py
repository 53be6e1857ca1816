# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""How far the fixed point's linear model holds (RECORD V Z K: a fixed_point_<V>_<Z>.json of fixed_point.py, the
cell, the apex-state component K of STATE_NAMES): one hop from the fixed point with that component moved by
-1..+1 residual units, the touchdown-phase rule applied from the record's model, beside the linear prediction A ds,
and the foot's arrival phase each hop then has (the rule holds it where its linear arrival prediction does)."""

import json
import sys

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton import FLOOR_TABLE
from hopnewton.tools.optimal.apex_hops import ApexHopper
from hopnewton.tools.optimal.floor_table import floor_cell
from studies.optimal.closed_loop import OUTPUT_SCALES, phase_rule, record_run
from studies.optimal.fixed_point import evaluate_hops

np.set_printoptions(linewidth=160, precision=3, suppress=True)
rec = json.load(open(sys.argv[1]))
model, gains = record_run(rec)
vx, z = float(sys.argv[2]), float(sys.argv[3])
sol = floor_cell(json.loads(FLOOR_TABLE.read_text()), vx, z)
k = int(sys.argv[4])
amps = np.array([-1, -0.6, -0.3, -0.1, 0, 0.1, 0.3, 0.6, 1.0])
h = ApexHopper(num_envs=len(amps))
pts = []
for a in amps:
    ds = np.zeros(4)
    ds[k] = a * OUTPUT_SCALES[k]
    dv = phase_rule(model.arrival, ds, np.zeros(6))
    pts.append((model.s_star + ds, model.v_star + dv))
r = evaluate_hops(h, sol, model, gains, pts, model.omega0)
y0 = r[4]["y"]
for a, o in zip(amps, r, strict=True):
    ds = np.zeros(4)
    ds[k] = a * OUTPUT_SCALES[k]
    lin = (model.a @ ds) / OUTPUT_SCALES
    name, off = ("pitch", "pitch_rate", "vx", "z")[k], (o["y"] - y0) / OUTPUT_SCALES
    print(f"{name} {a:+.1f} units: actual {off}  linear {lin}  phase {o['arrival_ms'] % 1:.3f}")
