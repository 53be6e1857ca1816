"""A grid cell's hop (the floor table, V Z) open loop in MuJoCo, apex to apex: the lateral state per apex."""

import json
import sys

import numpy as np

from hopnewton import FLOOR_TABLE
from hopnewton.physics.rotations import euler_zyx
from hopnewton.tools.optimal.apex_hops import ApexHopper
from hopnewton.tools.optimal.floor_table import solution_from_record
from hopnewton.tools.optimal.problem import throttles
from hopnewton.tools.optimal.replay import apex_state
from studies.optimal.closed_loop import _ff

d = json.loads(FLOOR_TABLE.read_text())["details"]
rec = next(c for c in d if c["vx_cmd_m_s"] == float(sys.argv[1]) and c["z_m"] == float(sys.argv[2]))
sol = solution_from_record(rec)
h = ApexHopper()
h.reset(*apex_state(sol))
u = throttles(sol.x, sol.n_ctrl, np.array([0, 1]))
for k in range(8):
    q, qd, _ = h.state()
    roll, _, yaw = euler_zyx(q[3:7])
    print(
        f"apex {k}: y {q[1]:+.2e} m, vy {qd[1]:+.2e}, roll {roll:+.2e} rad, roll rate {qd[3]:+.2e}, "
        f"yaw {yaw:+.2e}, yaw rate {qd[5]:+.2e}"
    )
    hop = h.hop(lambda c, cc, q, qd: _ff(u, c), 2 * sol.n_ctrl)
    if hop["fell"]:
        print("fell in hop", k + 1)
        break
