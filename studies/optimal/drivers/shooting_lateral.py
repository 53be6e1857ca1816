# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""The lateral state at each apex of a shooting.py run (RECORD SHOOTING V Z [ROLL ROLL_RATE ROLL_LEAN]: the fixed
point's record, a shooting_<V>_<Z>*.json, its cell, the roll-loop gains it ran with if not the record's): its hops
replayed with their inputs in a fresh hopper (the run is deterministic: the same hops), printing at each apex the
start's v_z, roll, roll rate, v_y, yaw and lateral position, and the hop's worst residual against the run's."""

import json
import sys
from dataclasses import replace

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton import FLOOR_TABLE
from hopnewton.physics.rotations import euler_zyx
from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
from hopnewton.tools.optimal.floor_table import floor_cell
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES
from hopnewton.tools.optimal.replay import hop_residual
from studies.optimal.closed_loop import controlled_step, record_run

rec = json.load(open(sys.argv[1]))
model, gains = record_run(rec)
if len(sys.argv) > 7:
    gains = replace(gains, roll=float(sys.argv[5]), roll_rate=float(sys.argv[6]), roll_lean=float(sys.argv[7]))
shot = json.load(open(sys.argv[2]))["summary"]
vx, z = float(sys.argv[3]), float(sys.argv[4])
sol = floor_cell(json.loads(FLOOR_TABLE.read_text()), vx, z)
print(
    f"roll loop {gains.roll:g}, {gains.roll_rate:g}, {gains.roll_lean:g}; at each hop's start: v_z [m/s], roll [rad], "
    "roll rate [rad/s], v_y [m/s], yaw [rad], y [m]; the hop's worst residual [units] (the run's)"
)
hopper = ApexHopper()
hopper.reset(*start_state(model.s_star), model.omega0)
for k, h in enumerate(shot["per_hop"]):
    start = hopper.state()
    q, qd = start[0], start[1]
    roll, _, yaw = euler_zyx(q[3:7])
    hop = hopper.hop(controlled_step(sol, np.array(h["inputs"]), model, gains, hopper), 2 * sol.n_ctrl)
    r = hop_residual(*start, *hopper.state(), hop["duration_s"], sol.vx_cmd_m_s, sol.z_m)
    worst = float(np.max(np.abs(r / RESIDUAL_SCALES)))
    print(
        f"  hop {k + 1}: {qd[2]:+.4f} {roll:+.5f} {qd[3]:+.4f} {qd[1]:+.4f} {yaw:+.4f} {q[1]:+.4f}; {worst:.2f} "
        f"({h['max_scaled_residual']:.2f})"
    )
