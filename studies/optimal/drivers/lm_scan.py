# ruff: noqa: E402  (warp.config is set before the hopnewton imports)
"""Why the fixed point's first Levenberg-Marquardt step fails from a floor table's optimized apex (FILE V Z): the
fixed-point residuals (``fixed_point.fp_residual``, FP_GAINS, the target phase 0.75) along each unknown of
FP_UNKNOWNS alone (40 values, +-0.4 units of the apex state, +-2 units of the inputs), then the forward-difference
Jacobian of ``find_fixed_point`` (its steps, 0.1 and 0.5 units) beside a central one (a fifth of those steps), and the
residual along the LM steps of both at four dampings, at 10 fractions of each step (every hop one env of a 40-env
``ApexHopper``); last, the optimized apex again from the rotor speeds its hop ended with, which ``find_fixed_point``
takes for its LM trials."""

import json
import sys

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING
from hopnewton.tools.optimal.apex_hops import ApexHopper
from hopnewton.tools.optimal.floor_table import solution_from_record
from hopnewton.tools.optimal.replay import apex_state
from studies.optimal.closed_loop import base_model
from studies.optimal.fixed_point import (
    FP_GAINS,
    FP_UNKNOWNS,
    PERIODIC,
    FixedPointConfig,
    _point,
    evaluate_hops,
    fp_residual,
)

np.set_printoptions(linewidth=200, precision=2, suppress=True)
vx, z = float(sys.argv[2]), float(sys.argv[3])
data = json.load(open(sys.argv[1]))
sol = solution_from_record(
    next(c for c in data["details"] if abs(c["vx_cmd_m_s"] - vx) < 1e-6 and abs(c["z_m"] - z) < 1e-6)
)
N, n = 40, len(FP_UNKNOWNS)
cfg = FixedPointConfig()
hopper = ApexHopper(num_envs=N)
model = base_model(sol, FP_GAINS, hopper)
s_opt, om = model.s_star.copy(), apex_state(sol)[2]


def evaluate(ps):
    pts = [_point(p, s_opt, sol.z_m) for p in ps]
    hops = evaluate_hops(hopper, sol, model, FP_GAINS, pts, om, cfg.max_compression_m)
    return np.array([fp_residual(h, s, sol, cfg) for h, (s, _) in zip(hops, pts, strict=True)]), hops


print("each unknown alone from the optimized apex: value [units], residuals (pitch, pitch rate, v_x, z, mean v_x,")
print("phase) [units], arrival [ms], largest compression [mm], power [W]")
for k in range(n):
    a = 0.4 if k < 3 else 2.0
    ts = np.linspace(-a, a, N)
    r, hops = evaluate([t * np.eye(n)[k] for t in ts])
    print(f"{FP_UNKNOWNS[k]}:")
    for t, rk, h in zip(ts, r, hops, strict=True):
        print(
            f"  {t:+.3f}: {rk[: PERIODIC + 1]} {h['arrival_ms']:.3f} {1000 * h['max_leg_q_m']:.2f} {h['power_w']:.4f}"
        )
steps = np.array([cfg.state_step] * 3 + [cfg.input_step] * (n - 3))
ps = [np.zeros(n)] + [steps[k] * np.eye(n)[k] for k in range(n)]
ps += [0.2 * steps[k] * np.eye(n)[k] * sgn for sgn in (1, -1) for k in range(n)]
r, hops = evaluate(ps)
om_end = hops[0]["omega_pair"]
t = np.array([h["arrival_ms"] for h in hops])
iphase = PERIODIC
r0 = r[0]
fwd = (r[1 : n + 1] - r0).T / steps
fwd[iphase] = (t[1 : n + 1] - t[0]) / steps / cfg.phase_scale
cen = (r[n + 1 : 2 * n + 1] - r[2 * n + 1 :]).T / (0.4 * steps)
cen[iphase] = (t[n + 1 : 2 * n + 1] - t[2 * n + 1 :]) / (0.4 * steps) / cfg.phase_scale
print(f"residuals at the optimized apex {r0[: PERIODIC + 1]}, sum of squares {np.sum(r0**2):.3f}")
print("Jacobian (rows pitch, pitch rate, v_x, z, mean v_x, phase; columns FP_UNKNOWNS), forward differences:")
print(fwd[: PERIODIC + 1])
print("central differences (a fifth of the steps):")
print(cen[: PERIODIC + 1])
trials, labels = [], []
for name, jac in (("forward", fwd), ("central", cen)):
    jtj, jtr = jac.T @ jac, jac.T @ r0
    scale = max(float(np.mean(np.diag(jtj))), 1e-12)
    for lam in scale * np.array([1e-4, 1e-2, 1.0, 1e2]):
        step = -np.linalg.solve(jtj + lam * np.eye(n), jtr)
        predicted = np.sum((r0 + jac @ step) ** 2)
        for f in (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0):
            trials.append(f * step)
            labels.append((name, lam / scale, f, step, predicted))
r, hops = evaluate(trials)
print("residual along the LM steps: Jacobian, damping / mean diagonal, fraction: sum of squares (linear prediction at")
print("the full step), residuals, arrival [ms]")
for (name, lam, f, step, predicted), rk, h in zip(labels, r, hops, strict=True):
    if f == 0.05:
        print(f"{name} {lam:g}: step {np.round(step, 3).tolist()}, predicted sum of squares {predicted:.3f}")
    print(f"  {f:.2f}: {np.sum(rk**2):8.3f} {rk[: PERIODIC + 1]} {h['arrival_ms']:.3f}")
pts = [_point(np.zeros(n), s_opt, sol.z_m)]
h_end = evaluate_hops(hopper, sol, model, FP_GAINS, pts, om_end, cfg.max_compression_m)[0]
r_end = fp_residual(h_end, pts[0][0], sol, cfg)
print(
    f"the optimized apex from the rotor speeds its hop ended with ({np.round(om_end, 4).tolist()} against "
    f"{np.round(om, 4).tolist()}): residuals {r_end[: PERIODIC + 1]}, sum of squares {np.sum(r_end**2):.3f}"
)
