# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""One hop JSON (or a floor table's cell: FILE V Z) in MuJoCo, apex to apex: the stride model's fit, then N hops
under three controllers (open loop; the inner pitch and roll loops alone; the stride controller with them, what
``hold`` runs without --fixed-point), and the one-hop map's jump: one feed-forward hop from the optimized apex and from
0.5 mm above it."""

import json
import sys
import time

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.apex_hops import ApexHopper
from hopnewton.tools.optimal.floor_table import solution_from_record
from hopnewton.tools.optimal.kernels import RESIDUAL_NAMES
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES
from hopnewton.tools.optimal.replay import apex_state
from studies.optimal.closed_loop import (
    OUTPUT_SCALES,
    STATE_STEPS,
    StrideGains,
    _one_hop,
    boundary_state,
    closed_loop,
    fit_stride_model,
)

data = json.load(open(sys.argv[1]))
if "details" in data:
    vx, z = float(sys.argv[2]), float(sys.argv[3])
    data = next(c for c in data["details"] if abs(c["vx_cmd_m_s"] - vx) < 1e-6 and abs(c["z_m"] - z) < 1e-6)
hops = int(sys.argv[-1])
sol = solution_from_record(data)
print(f"hop v_x {sol.vx_cmd_m_s:g} m/s, z {sol.z_m:g} m, floor {sol.mean_power_w:.4f} W, period {sol.period_s:.2f} s")
np.set_printoptions(linewidth=160, precision=2, suppress=True)

hopper = ApexHopper()
q0, qd0, om0 = apex_state(sol)
s0 = boundary_state(q0, qd0)[:4]
for dz in (0.0, 0.0005):
    r = _one_hop(hopper, sol, s0 + np.array([0.0, 0.0, 0.0, dz]), om0, lambda c, u, s: u)
    h = r["hop"]
    print(
        f"feed-forward hop from the apex {1000 * dz:+.1f} mm: outputs - targets "
        f"{(r['y'] - np.r_[s0, sol.vx_cmd_m_s]) / OUTPUT_SCALES} units (pitch, pitch rate, v_x, z, mean v_x); "
        f"leg compression max {1000 * h['leg_q'].max():.1f} mm (end-stop 100 mm), "
        f"body z min {h['pos_w'][:, 2].min():.4f} m"
    )

t0 = time.perf_counter()
model = fit_stride_model(sol, hopper=hopper, log=print)
print(f"fit: {time.perf_counter() - t0:.0f} s")
print("A (per difference step, in units):\n", model.a * STATE_STEPS / OUTPUT_SCALES[:, None])
print("B (per input unit, in units):\n", model.b / OUTPUT_SCALES[:, None])
for name, gains in [
    ("open loop", StrideGains(pitch=0.0, pitch_rate=0.0, roll=0.0, roll_rate=0.0, max_input=0.0)),
    ("inner pitch and roll loops alone", StrideGains(max_input=0.0)),
    ("stride controller (default)", StrideGains()),
]:
    t0 = time.perf_counter()
    s = closed_loop(sol, hops, gains, model=model)["summary"]
    worst = [
        RESIDUAL_NAMES[int(np.argmax(np.abs([h["residual"][k] for k in RESIDUAL_NAMES]) / RESIDUAL_SCALES))]
        for h in s["per_hop"]
    ]
    print(
        f"{name}: {s['hops_run']} of {hops} hops, fell {s['fell']}, {s['mean_power_w']:.4f} W "
        f"({100 * s['excess_over_floor']:+.1f} % over the floor) over the hops before a fall, "
        f"{s['periodic_hops']} hops within one unit ({time.perf_counter() - t0:.0f} s)"
    )
    for k, h in enumerate(s["per_hop"]):
        print(
            f"  hop {k + 1}: worst {h['max_scaled_residual']:.2f} units ({worst[k]}), {h['mean_power_w']:.4f} W, "
            f"{h['duration_s']:.3f} s, apex {h['max_height_m']:.3f} m, inputs {np.round(h['inputs'], 2).tolist()}"
        )
