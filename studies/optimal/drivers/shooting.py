# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""HOPS hops around a MuJoCo fixed point with each hop's inputs solved in MuJoCo itself (RECORD V Z HOPS [ROLL
ROLL_RATE ROLL_LEAN]: a
fixed_point_<V>_<Z>*.json of fixed_point.py, its cell; ``shooting.shooting_closed_loop`` on the record's model and
gains, with the roll loop's gains ROLL ROLL_RATE ROLL_LEAN where given, and _roll<ROLL>_<ROLL_RATE>_<ROLL_LEAN> in
the name): per hop the worst residual, the power, the planned and the achieved next apex (outputs - the fixed point's,
in units; the two agree where the planning envs run the main hopper's hop exactly) and the inputs. The record goes to
docs/optimal_logs/closed_loop/shooting_<V>_<Z>.json."""

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton import FLOOR_TABLE
from hopnewton.tools.optimal.floor_table import floor_cell, jsonable
from studies.optimal import LOGS
from studies.optimal.closed_loop import record_run
from studies.optimal.shooting import shooting_closed_loop

rec = json.load(open(sys.argv[1]))
model, gains = record_run(rec)
vx, z, hops = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
tag = ""
if len(sys.argv) > 7:
    roll, rate, lean = (float(a) for a in sys.argv[5:8])
    gains, tag = replace(gains, roll=roll, roll_rate=rate, roll_lean=lean), "_roll" + "_".join(sys.argv[5:8])
print(f"roll loop: {gains.roll:g} per rad, {gains.roll_rate:g} per rad/s, {gains.roll_lean:g} rad per m/s of v_y")
sol = floor_cell(json.loads(FLOOR_TABLE.read_text()), vx, z)
print(
    f"{Path(sys.argv[1]).name}: fixed point {rec['report']['fixed_point']['power_w']:.4f} W, floor "
    f"{sol.mean_power_w:.4f} W; outputs (pitch, pitch rate, v_x, z, mean v_x) - the fixed point's, in units"
)
t0 = time.perf_counter()
s = shooting_closed_loop(sol, hops, model, gains, log=print)["summary"]
print(
    f"{s['hops_run']} of {hops} hops, fell {s['fell']}, {s['mean_power_w']:.4f} W ({100 * s['excess_over_floor']:+.1f} "
    f"% over the floor) over the hops before a fall, {s['periodic_hops']} hops within one unit "
    f"({time.perf_counter() - t0:.0f} s)"
)
out = LOGS / "closed_loop" / f"shooting_{vx:g}_{z:g}{tag}.json"
out.write_text(json.dumps({"command": " ".join(sys.argv), "summary": s}, indent=1, default=jsonable))
print(f"wrote {out.name}")
