# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""Why MuJoCo's one-hop map has no smooth fixed point at the headline hop: one hop (feed-forward and the inner flight
loops, the touchdown-interpolated phase) from the optimized apex with the apex height moved by -2..+2 mm (21 envs of
one batched ApexHopper), and the two hops on either side of the first jump side by side around the touchdown."""

import json
import sys

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
from hopnewton.tools.optimal.floor_table import solution_from_record
from hopnewton.tools.optimal.replay import apex_state
from studies.optimal.closed_loop import (
    OUTPUT_SCALES,
    StrideGains,
    base_model,
    controlled_step,
)
from studies.optimal.fixed_point import evaluate_hops

np.set_printoptions(linewidth=160, precision=2, suppress=True)
vx, z = float(sys.argv[2]), float(sys.argv[3])
data = json.load(open(sys.argv[1]))
sol = solution_from_record(
    next(c for c in data["details"] if abs(c["vx_cmd_m_s"] - vx) < 1e-6 and abs(c["z_m"] - z) < 1e-6)
)
gains = StrideGains(interpolate=True)
dz = np.linspace(-0.002, 0.002, 21)
hopper = ApexHopper(num_envs=len(dz))
model = base_model(sol, gains, hopper)
om = apex_state(sol)[2]
zero = np.zeros(4)
hops = evaluate_hops(hopper, sol, model, gains, [(model.s_star + [0, 0, 0, d], zero) for d in dz], om, 0.097)
print("apex height moved by [mm]: next apex - start and mean speed - command [units] (pitch, pitch rate, v_x, z,")
print("mean v_x), power [W], largest leg compression [mm] (end-stop 100), hop duration [s]")
for d, h in zip(dz, hops, strict=True):
    off = (h["y"] - np.r_[model.s_star[:3], z, vx]) / OUTPUT_SCALES
    print(f"  {1000 * d:+.1f}: {off} {h['power_w']:.4f} W, {1000 * h['max_leg_q_m']:.2f} mm, {h['duration_s']:.3f} s")
worst = np.array([np.max(np.abs((h["y"] - np.r_[model.s_star[:3], z, vx]) / OUTPUT_SCALES)) for h in hops])
k = int(np.argmax(np.abs(np.diff(worst))))
print(f"largest jump between {1000 * dz[k]:+.1f} and {1000 * dz[k + 1]:+.1f} mm; those two hops, ms by ms:")
single = ApexHopper()
tr = []
for d in dz[k : k + 2]:
    single.reset(*start_state(model.s_star + [0, 0, 0, d]), om)
    tr.append(single.hop(controlled_step(sol, zero, model, gains, single), 2 * sol.n_ctrl))
a, b = tr
n = min(len(a["contact"]), len(b["contact"]))
first = int(np.flatnonzero(a["contact"][:n] + b["contact"][:n])[0])
print("  ms: foot height above the ground [mm], leg compression [mm], v_z [m/s] (hop a | hop b)")
for i in range(first - 3, first + 8):
    print(
        f"  {i + 1}: {1000 * a['foot_height_m'][i]:+.3f} {1000 * a['leg_q'][i]:.3f} {a['lin_vel_w'][i, 2]:+.4f} | "
        f"{1000 * b['foot_height_m'][i]:+.3f} {1000 * b['leg_q'][i]:.3f} {b['lin_vel_w'][i, 2]:+.4f}"
    )
