# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""A floor table's cell (FILE V Z HOPS [BRAKE [PITCH PITCH_RATE [DESCENT [PHASE [apex]]]]]) in MuJoCo around MuJoCo's
own fixed point: the Levenberg-Marquardt fixed point of the one-hop map with the touchdown phase
(``fixed_point.find_fixed_point``, from the optimized apex and the feed-forward, the brake input starting at BRAKE
units, default 0; with BRAKE > 0 the compression residual is on: the leg kept off its end-stop,
``FixedPointConfig(compression_speed_scale=0.05)``), the map there by central differences and its eigenvalues, the
LQR gain, then HOPS hops under three controllers: the fixed point's inputs alone, the touchdown-phase rule alone, the
phase rule with the LQR; the record goes to docs/optimal_logs/closed_loop/fixed_point_<V>_<Z>.json (with PITCH
PITCH_RATE, the inner pitch loop's gains instead of FP_GAINS', and _pitch<PITCH>_<PITCH_RATE> in the name; with
DESCENT, the descent input starting there, and _descent<DESCENT> in the name; with PHASE, ``FixedPointConfig.phase``,
and _phase<PHASE>; with apex, ``StrideGains(apex_time=True)`` and the start's v_z in the phase rule, and _apex)."""

import json
import sys
import time
from dataclasses import replace

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.floor_table import jsonable, solution_from_record
from hopnewton.tools.optimal.kernels import RESIDUAL_NAMES
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES
from studies.optimal import LOGS
from studies.optimal.closed_loop import closed_loop
from studies.optimal.fixed_point import FP_GAINS, FP_UNKNOWNS, FixedPointConfig, fixed_point_model

np.set_printoptions(linewidth=160, precision=3, suppress=True)
vx, z, hops = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
brake = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0
gains = FP_GAINS if len(sys.argv) <= 6 else replace(FP_GAINS, pitch=float(sys.argv[6]), pitch_rate=float(sys.argv[7]))
tag = "" if len(sys.argv) <= 6 else f"_pitch{sys.argv[6]}_{sys.argv[7]}"
descent = float(sys.argv[8]) if len(sys.argv) > 8 else 0.0
tag += f"_descent{sys.argv[8]}" if len(sys.argv) > 8 else ""
phase = float(sys.argv[9]) if len(sys.argv) > 9 else FixedPointConfig.phase
tag += f"_phase{sys.argv[9]}" if len(sys.argv) > 9 else ""
if len(sys.argv) > 10 and sys.argv[10] == "apex":
    gains, tag = replace(gains, apex_time=True), tag + "_apex"
data = json.load(open(sys.argv[1]))
cell = next(c for c in data["details"] if abs(c["vx_cmd_m_s"] - vx) < 1e-6 and abs(c["z_m"] - z) < 1e-6)
sol = solution_from_record(cell)
print(
    f"hop v_x {vx:g} m/s, z {z:g} m, floor {sol.mean_power_w:.4f} W, period {sol.period_s:.2f} s, brake start {brake:g}"
)
t0 = time.perf_counter()
start = np.zeros(len(FP_UNKNOWNS))
start[FP_UNKNOWNS.index("brake")] = brake
start[FP_UNKNOWNS.index("descent")] = descent
cfg = FixedPointConfig(compression_speed_scale=0.05 if brake > 0 else 0.0, phase=phase)
print(
    f"inner pitch loop: {gains.pitch:g} per rad, {gains.pitch_rate:g} per rad/s; phase {cfg.phase:g}, apex time "
    f"{gains.apex_time}"
)
model, report = fixed_point_model(sol, gains, cfg, log=print, start=start)
print(f"fixed point and map: {time.perf_counter() - t0:.0f} s")
print("A, descent input fixed (apex state, residual units per unit):\n", np.array(report["a_raw_units"]))
print("A under the phase rule:\n", np.array(report["a_units"]))
print("B (per input unit):\n", np.array(report["b_units"]))
ev, vec = np.linalg.eig(np.array(report["a_units"]))
for e, v in zip(ev, vec.T, strict=True):
    print(f"  eigenvalue {e:.3f} (|{abs(e):.3f}|), eigenvector (pitch, pitch rate, v_x, z) {np.round(v, 2)}")
print("LQR gain (input units per residual unit):\n", np.array(report["gain_units"]))
runs = {}
for name, g in [
    ("fixed point's inputs alone", replace(gains, max_input=0.0)),
    ("touchdown-phase rule alone", replace(gains, feedback=0.0)),
    ("phase rule and LQR", gains),
]:
    t0 = time.perf_counter()
    s = closed_loop(sol, hops, g, model=model)["summary"]
    runs[name] = s
    print(
        f"{name}: {s['hops_run']} of {hops} hops, fell {s['fell']}, {s['mean_power_w']:.4f} W "
        f"({100 * s['excess_over_floor']:+.1f} % over the floor) over the hops before a fall, "
        f"{s['periodic_hops']} hops within one unit ({time.perf_counter() - t0:.0f} s)"
    )
    for k, h in enumerate(s["per_hop"]):
        r = np.array([h["residual"][n] for n in RESIDUAL_NAMES]) / RESIDUAL_SCALES
        print(
            f"  hop {k + 1}: worst {h['max_scaled_residual']:.2f} units ({RESIDUAL_NAMES[int(np.argmax(np.abs(r)))]}), "
            f"{h['mean_power_w']:.4f} W, {h['duration_s']:.3f} s, inputs {np.round(h['inputs'], 2).tolist()}"
        )
out = LOGS / "closed_loop" / f"fixed_point_{vx:g}_{z:g}{'_brake' if brake > 0 else ''}{tag}.json"
out.write_text(json.dumps({"command": " ".join(sys.argv), "report": report, "runs": runs}, indent=1, default=jsonable))
print(f"wrote {out.name}")
