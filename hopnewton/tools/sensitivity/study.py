"""The whole study (sweep, identification, diagnostics), its figures and its Markdown tables."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import warp as wp

from hopnewton import REPO_ROOT
from hopnewton.tools.sensitivity.contact import (
    _check_positive,
    damping_ratio,
    drestitution_dkd,
    isolated_contact_duration,
    restitution_from_kd,
)
from hopnewton.tools.sensitivity.identify import HeightFit, IdentConfig, foot_flight_weights, height_loss_np, identify
from hopnewton.tools.sensitivity.touchdown import (
    LEG_DOF,
    QDOT_NAMES,
    ImpactConfig,
    TouchdownSim,
    impact_point,
    leg_spring_check,
)


def diagnostics(sim: TouchdownSim) -> dict:
    """The evidence behind three statements of docs/SENSITIVITY.md (all at the nominal kd, m_b).

    fd_steps: tape vs central FD with 2.5 % and 5 % steps and vs the slope of a cubic fit over
    +-10 % (8 points), for the two worst sweep columns: FD noise (k = 25, v = 0.5, m_b column) and a
    damper-switching kink (k = 3000, v = 0.5, kd column). foot_vz: the foot's vertical velocity at
    each step of the window for the latter. double_backward: the mass gradient of qdot_leg after a
    2-step touchdown from a first and a second backward pass over one tape. loss_steps: the
    noise-free NLL per sample along kd (true m_b) of the identification data, all samples and with
    the foot cut at re-landing.
    """
    kd0, m0, k_nom = sim.cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, sim.nominal_leg_k_n_m
    out: dict = {"fd_steps": []}
    for k, v, col in ((25.0, 0.5, 1), (3000.0, 0.5, 0)):
        sim.set_params(kd0, m0, k)
        jac, _ = sim.qdot_jacobian(v)
        p0 = (kd0, m0)[col]
        rel = np.array([-0.1, -0.075, -0.05, -0.025, 0.025, 0.05, 0.075, 0.1])
        ys = []
        for r in rel:
            xi = [kd0, m0]
            xi[col] = p0 * (1.0 + r)
            sim.set_params(xi[0], xi[1], k)
            ys.append(sim.qdot_after(v))
        ys = np.array(ys)
        entry = {"leg_k_n_m": k, "v_td_m_s": v, "param": ("kd", "m_b")[col]}
        for row, name in ((2, "vz_b"), (LEG_DOF, "qd_leg")):
            entry[name] = {
                "tape": float(jac[row, col]),
                "fd_2.5pct": float((ys[4, row] - ys[3, row]) / (0.05 * p0)),
                "fd_5pct": float((ys[5, row] - ys[2, row]) / (0.1 * p0)),
                "cubic_fit": float(np.polyfit(rel * p0, ys[:, row], 3)[-2]),
            }
        out["fd_steps"].append(entry)
    sim.set_params(kd0, m0, 3000.0)
    q0, qd0 = sim.touchdown_state(0.5)
    foot_vz = []
    sim.rollout(q0, qd0, sim.window_steps, on_step=lambda i, s: foot_vz.append(float(s.body_qd.numpy()[sim.foot][2])))
    out["foot_vz_k3000_v0p5"] = foot_vz

    sim.set_params(kd0, m0, k_nom)
    q0, qd0 = sim.touchdown_state(1.0)
    tape = wp.Tape()
    with tape:
        sim.rollout(q0, qd0, 2)
    joint_qd = sim.states[2].joint_qd
    seed = np.zeros(7, np.float32)
    seed[LEG_DOF] = 1.0
    grads = []
    for _ in range(2):
        tape.backward(grads={joint_qd: wp.array(seed, dtype=float, device=sim.device)})
        grads.append(float(sim.param_grads()[1]))
        tape.zero()
    tape.reset()
    h = 0.05 * m0
    outs = []
    for sign in (1.0, -1.0):
        sim.set_params(kd0, m0 + sign * h)
        sim.rollout(q0, qd0, 2)
        outs.append(float(sim.states[2].joint_qd.numpy()[LEG_DOF]))
    sim.set_params(kd0, m0)
    out["double_backward"] = {
        "dqd_leg_dm_b_first": grads[0],
        "dqd_leg_dm_b_second": grads[1],
        "dqd_leg_dm_b_fd": (outs[0] - outs[1]) / (2.0 * h),
    }

    icfg = IdentConfig()
    fit = HeightFit(sim, icfg)
    z_true = fit.heights(icfg.true_kd_ns_m, icfg.true_body_mass_kg)
    w_cut = foot_flight_weights(z_true, sim.inertia.foot_radius_m)
    rows = []
    for kd in (7.95, 7.975, 8.0, 8.025):
        z = fit.heights(kd, icfg.true_body_mass_kg)
        rows.append(
            {
                "kd": kd,
                "nll_all": height_loss_np(z, z_true, icfg.noise_m) / z.size,
                "nll_cut": height_loss_np(z, z_true, icfg.noise_m, w_cut) / float(w_cut.sum()),
            }
        )
    out["loss_steps"] = rows
    sim.set_params(kd0, m0, k_nom)
    return out


QUICK = {"leg_k_n_m": [25.0, 75.0, 1000.0], "v_td_m_s": [1.0, 3.0], "seeds": [0], "id_duration_s": 0.06}


FULL = {
    "leg_k_n_m": [25.0, 50.0, 75.0, 150.0, 300.0, 600.0, 1000.0, 3000.0, 10000.0],
    "v_td_m_s": [0.5, 1.0, 2.0, 3.0],
    "seeds": [0, 1, 2, 3, 4],
    "id_duration_s": 0.08,
}


def study_settings(
    quick: bool = False,
    device: str = "cpu",
    leg_k_n_m: list[float] | None = None,
    v_td_m_s: list[float] | None = None,
    seeds: list[int] | None = None,
) -> tuple[list[float], list[float], list[int]]:
    """The sweep's stiffnesses, speeds and seeds (the preset's where None), checked; ValueError for a bad one."""
    preset = QUICK if quick else FULL
    leg_k_n_m = list(preset["leg_k_n_m"] if leg_k_n_m is None else leg_k_n_m)
    v_td_m_s = list(preset["v_td_m_s"] if v_td_m_s is None else v_td_m_s)
    seeds = list(preset["seeds"] if seeds is None else seeds)
    for k in leg_k_n_m:
        _check_positive("leg stiffness", k)
    for v in v_td_m_s:
        _check_positive("touchdown velocity", v)
    if not leg_k_n_m or not v_td_m_s or not seeds:
        raise ValueError("need at least one leg stiffness, one touchdown velocity and one seed")
    try:
        wp.get_device(device)
    except Exception as exc:  # Warp raises ValueError or RuntimeError depending on the identifier
        raise ValueError(f"unknown Warp device {device!r}: {exc}") from None
    return leg_k_n_m, v_td_m_s, seeds


def run_study(
    quick: bool = False,
    device: str = "cpu",
    leg_k_n_m: list[float] | None = None,
    v_td_m_s: list[float] | None = None,
    seeds: list[int] | None = None,
    log=print,
) -> dict:
    """The whole experiment: sweep J_xi over (k, v_td), gradient checks, eq. (1), identification."""
    preset = QUICK if quick else FULL
    leg_k_n_m, v_td_m_s, seeds = study_settings(quick, device, leg_k_n_m, v_td_m_s, seeds)
    t_start = time.perf_counter()
    cfg = ImpactConfig(device=device)
    icfg = IdentConfig(seeds=seeds, duration_s=preset["id_duration_s"])
    n_max = int(round(max(icfg.duration_s, 0.08) / cfg.dt_s))
    sim = TouchdownSim(cfg, max_steps=n_max)
    nominal_k = sim.nominal_leg_k_n_m
    e_sim, de_sim = sim.isolated_foot_restitution(cfg.contact_kd_ns_m)
    m_f = sim.inertia.foot_mass_kg
    restitution = {
        "kd_ns_m": cfg.contact_kd_ns_m,
        "contact_ke_n_m": cfg.contact_ke_n_m,
        "foot_mass_kg": m_f,
        "foot_radius_m": sim.inertia.foot_radius_m,
        "zeta": damping_ratio(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "e_closed_form": restitution_from_kd(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "e_sim": e_sim,
        "de_sim_dkd": de_sim,
        "de_closed_form_dkd": drestitution_dkd(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "isolated_contact_duration_s": isolated_contact_duration(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
    }
    log(f"restitution: e_sim={e_sim:.4f} (closed form {restitution['e_closed_form']:.4f}) at kd={cfg.contact_kd_ns_m}")
    sim.set_params(cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, nominal_k)
    spring = leg_spring_check(sim)
    log(f"leg spring: q_max {spring['q_max_sim_m']:.4f} m (spring-mass {spring['q_max_spring_mass_m']:.4f} m)")

    sweep = []
    for k in leg_k_n_m:
        for v in v_td_m_s:
            row = impact_point(sim, k, v)
            sweep.append(row)
            log(
                f"k={k:7.1f} N/m v={v:.2f} m/s  cond={row['cond_J_rel']:8.2f}  "
                f"tape-vs-FD err kd {row['tape_vs_fd_rel_err'][0]:.2e} m {row['tape_vs_fd_rel_err'][1]:.2e}  "
                f"tape-vs-eq1 kd {row['tape_vs_eq1_rel_err'][0]:.3f}"
            )
    sim.set_params(cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, nominal_k)

    window_check = []
    if not quick:
        long_window = TouchdownSim(ImpactConfig(device=device, window_s=6.0e-3), max_steps=32)
        v_ref = 1.0 if 1.0 in v_td_m_s else v_td_m_s[0]
        for k in leg_k_n_m:
            row = impact_point(long_window, k, v_ref)
            row["window_s"] = 6.0e-3
            window_check.append(row)
            log(f"window 6 ms k={k:.0f}: cond={row['cond_J_rel']:.2f}")

    dt_check = []
    if not quick:
        fine = TouchdownSim(ImpactConfig(device=device, dt_s=1.0e-4), max_steps=64)
        for k in (nominal_k, 1000.0):
            row = impact_point(fine, k, 1.0)
            row["dt_s"] = 1.0e-4
            dt_check.append(row)
            log(f"dt=0.1 ms k={k:.0f}: cond={row['cond_J_rel']:.2f} e_sim={row['e_sim']:.4f}")

    ident = identify(sim, icfg)
    log(
        f"identification: max |rel err| kd {ident['max_abs_rel_err_kd']:.4f}, m_b {ident['max_abs_rel_err_m_b']:.4f} "
        f"(CRLB std {ident['crlb_rel_std']['kd']:.4f}, {ident['crlb_rel_std']['m_b']:.4f})"
    )
    ident_noisy = ident_all = diag = None
    if not quick:
        noisy = IdentConfig(seeds=[0], duration_s=icfg.duration_s, noise_m=5.0e-4)
        ident_noisy = identify(sim, noisy)
        log("identification with all foot samples (no cut at re-landing)")
        ident_all = identify(sim, IdentConfig(seeds=seeds, duration_s=icfg.duration_s, foot_cut=False))
        log("diagnostics")
        diag = diagnostics(sim)
        log(f"identification at 0.5 mm noise: rel err kd {ident_noisy['runs'][0]['rel_err_kd']:.4f}")

    return {
        "mode": "quick" if quick else "full",
        "config": asdict(cfg),
        "definitions": {
            "qdot": list(QDOT_NAMES),
            "xi": ["contact damping kd [N s/m] (foot and ground)", "body mass m_b [kg]"],
            "qdot_plus": f"joint_qd {cfg.window_s * 1e3:.1f} ms after touchdown",
            "J_rel": "d(qdot+/v_td)/d ln(xi): columns scaled by nominal (kd, m_b), rows by 1/v_td",
            "cond": "sigma_max/sigma_min of J_rel (7x2)",
            "eq1": "Delta = I - M^-1 J_c^T Lambda (I+E) J_c with e = e_sim, kd column via de_sim/dkd",
        },
        "nominal": {"leg_k_n_m": nominal_k, "body_mass_kg": sim.nominal_body_mass_kg},
        "restitution": restitution,
        "leg_spring_check": spring,
        "sweep": sweep,
        "dt_check": dt_check,
        "window_check": window_check,
        "identification": ident,
        "identification_0p5mm": ident_noisy,
        "identification_all_samples": ident_all,
        "diagnostics": diag,
        "runtime_s": time.perf_counter() - t_start,
    }


def make_figures(results: dict, fig_dir: str | Path) -> list[str]:
    """Write sensitivity_condition.png, sensitivity_gradcheck.png and sensitivity_identification.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    sweep = results["sweep"]
    vs = sorted({r["v_td_m_s"] for r in sweep})
    paths = []

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for v in vs:
        rows = sorted((r for r in sweep if r["v_td_m_s"] == v), key=lambda r: r["leg_k_n_m"])
        ax[0].loglog([r["leg_k_n_m"] for r in rows], [r["cond_J_rel"] for r in rows], "o-", label=f"v_td={v:g} m/s")
    wc = sorted(results.get("window_check") or [], key=lambda r: r["leg_k_n_m"])
    if wc:
        ax[0].loglog(
            [r["leg_k_n_m"] for r in wc],
            [r["cond_J_rel"] for r in wc],
            "k--",
            label=f"v_td={wc[0]['v_td_m_s']:g}, 6 ms window",
        )
    ax[0].axvline(results["nominal"]["leg_k_n_m"], color="0.6", ls=":", label="Table I k")
    ax[0].set_xlabel("leg stiffness k [N/m]")
    ax[0].set_ylabel(f"cond(J_xi), relative parameters, {results['config']['window_s'] * 1e3:g} ms window")
    ax[0].set_title("eq. (1) gives cond = inf (mass column 0)")
    ax[0].legend(fontsize=8)
    v_ref = 1.0 if 1.0 in vs else vs[0]
    rows = sorted((r for r in sweep if r["v_td_m_s"] == v_ref), key=lambda r: r["leg_k_n_m"])
    kk = [r["leg_k_n_m"] for r in rows]
    rel = [np.array(r["J_rel"]) for r in rows]
    ax[1].loglog(kk, [np.linalg.norm(j[:, 0]) for j in rel], "o-", label="|dqdot+/d ln kd| / v_td (tape)")
    ax[1].loglog(kk, [np.linalg.norm(j[:, 1]) for j in rel], "s-", label="|dqdot+/d ln m_b| / v_td (tape)")
    eq1 = [np.linalg.norm(np.array(r["J_eq1"])[:, 0]) * results["restitution"]["kd_ns_m"] / v_ref for r in rows]
    ax[1].loglog(kk, eq1, "k--", label="|dqdot+/d ln kd| / v_td, eq. (1)")
    ax[1].set_xlabel("leg stiffness k [N/m]")
    ax[1].set_ylabel("relative sensitivity")
    ax[1].set_title(f"J_xi columns at v_td = {v_ref:g} m/s")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    p = fig_dir / "sensitivity_condition.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))

    fig, ax = plt.subplots(figsize=(5, 4.5))
    for col, marker, name in ((0, "o", "d/d kd"), (1, "s", "d/d m_b")):
        t = np.concatenate([np.array(r["J_tape"])[:, col] for r in sweep])
        f = np.concatenate([np.array(r["J_fd"])[:, col] for r in sweep])
        keep = np.abs(f) > 1e-6
        ax.loglog(np.abs(f[keep]), np.abs(t[keep]), marker, mfc="none", label=name)
    lim = ax.get_xlim()
    ax.loglog(lim, lim, "k-", lw=0.8)
    ax.set_xlabel("|central finite difference|")
    ax.set_ylabel("|tape gradient|")
    worst = max(max(r["tape_vs_fd_rel_err"]) for r in sweep)
    ax.set_title(f"J_xi entries, all sweep points\nworst column error {worst:.1%}")
    ax.legend()
    fig.tight_layout()
    p = fig_dir / "sensitivity_gradcheck.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))

    ident = results["identification"]
    run = ident["runs"][0]
    cfg = ident["config"]
    z_true = np.array(ident["z_true"])
    t_ms = np.arange(1, len(z_true) + 1) * cfg["sample_every"] * results["config"]["dt_s"] * 1e3
    rng = np.random.default_rng(run["seed"])
    z_meas = z_true + rng.normal(0.0, cfg["noise_m"], size=z_true.shape)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(t_ms, z_meas[:, 0] * 1e3, ".", ms=3, color="C0", label="body z measured")
    ax[0].plot(t_ms, z_true[:, 0] * 1e3, "-", lw=1, color="C0", label="body z truth")
    foot_ax = ax[0].twinx()
    foot_ax.plot(t_ms, z_meas[:, 1] * 1e3, ".", ms=3, color="C3", label="foot z measured")
    foot_ax.plot(t_ms, z_true[:, 1] * 1e3, "-", lw=1, color="C3", label="foot z truth")
    foot_ax.set_ylabel("foot centre height [mm]", color="C3")
    used = foot_flight_weights(z_meas, results["restitution"].get("foot_radius_m", 0.01))[:, 1]
    if used.min() == 0.0:
        t_cut = t_ms[int(np.argmin(used))]
        foot_ax.axvspan(t_cut, t_ms[-1], color="C3", alpha=0.07, label="foot samples not fitted")
    ax[0].set_xlabel("time after touchdown [ms]")
    ax[0].set_ylabel("body COM height [mm]", color="C0")
    ax[0].set_title(f"touchdown at {cfg['v_td_m_s']} m/s, noise {cfg['noise_m'] * 1e3:g} mm, seed {run['seed']}")
    lines = ax[0].get_legend_handles_labels()
    foot_lines = foot_ax.get_legend_handles_labels()
    ax[0].legend(lines[0] + foot_lines[0], lines[1] + foot_lines[1], fontsize=8, loc="upper right")
    hist = run["history"]
    ax[1].plot([h["kd"] / cfg["true_kd_ns_m"] for h in hist], "o-", ms=3, label="kd / kd_true")
    ax[1].plot([h["m_b"] / cfg["true_body_mass_kg"] for h in hist], "s-", ms=3, label="m_b / m_b_true")
    ax[1].axhspan(0.98, 1.02, color="0.85", label="+-2%")
    ax[1].set_xlabel("objective evaluation (L-BFGS-B, tape gradient)")
    ax[1].set_ylabel("estimate / truth")
    ax[1].set_yscale("log")
    ax[1].set_ylim(0.2, 5.0)
    ax[1].legend(fontsize=8)
    ax[1].set_title(f"kd err {run['rel_err_kd']:+.2%}, m_b err {run['rel_err_m_b']:+.2%}")
    fig.tight_layout()
    p = fig_dir / "sensitivity_identification.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))
    return paths


def markdown_tables(results: dict) -> str:
    """The tables of docs/SENSITIVITY.md, rendered from a results dict (docs/sensitivity.json)."""
    sweep = results["sweep"]
    ks = sorted({r["leg_k_n_m"] for r in sweep})
    vs = sorted({r["v_td_m_s"] for r in sweep})
    by = {(r["leg_k_n_m"], r["v_td_m_s"]): r for r in sweep}
    out = ["cond(J_rel), rows leg stiffness k [N/m], columns touchdown speed v_td [m/s]:", ""]
    out.append("| k \\ v_td | " + " | ".join(f"{v:g}" for v in vs) + " |")
    out.append("|---" * (len(vs) + 1) + "|")
    for k in ks:
        out.append(f"| {k:g} | " + " | ".join(f"{by[(k, v)]['cond_J_rel']:.1f}" for v in vs) + " |")
    v_ref = 1.0 if 1.0 in vs else vs[0]
    out += [
        "",
        f"Per stiffness at v_td = {v_ref:g} m/s (J_rel columns: d(qdot+/v_td)/d ln kd, d(qdot+/v_td)/d ln m_b):",
        "",
    ]
    out.append(
        "| k [N/m] | qdot+ vz_b, qd_leg [m/s] | kd column (vz_b, qd_leg) | m_b column (vz_b, qd_leg) | cond | "
        "tape vs FD err kd / m_b | tape vs eq. (1) err, kd column |"
    )
    out.append("|---|---|---|---|---|---|---|")
    for k in ks:
        r = by[(k, v_ref)]
        j = np.array(r["J_rel"])
        q = r["qdot_plus"]
        fd = r["tape_vs_fd_rel_err"]
        out.append(
            f"| {k:g} | {q[2]:.3f}, {q[6]:.3f} | {j[2, 0]:+.4f}, {j[6, 0]:+.4f} | {j[2, 1]:+.4f}, {j[6, 1]:+.4f} | "
            f"{r['cond_J_rel']:.1f} | {fd[0]:.1%} / {fd[1]:.1%} | {r['tape_vs_eq1_rel_err'][0]:.1%} |"
        )
    worst = max(sweep, key=lambda r: max(r["tape_vs_fd_rel_err"]))
    out += [
        "",
        f"Worst tape-vs-FD column error over all {len(sweep)} points: {max(worst['tape_vs_fd_rel_err']):.1%} "
        f"(k = {worst['leg_k_n_m']:g} N/m, v_td = {worst['v_td_m_s']:g} m/s); median "
        f"{np.median([max(r['tape_vs_fd_rel_err']) for r in sweep]):.2%}.",
    ]
    for name, rows in (("window_check", results.get("window_check")), ("dt_check", results.get("dt_check"))):
        if rows:
            out += ["", f"{name}:", "", "| k [N/m] | window [ms] | dt [ms] | cond | e_sim | kd col | m_b col |"]
            out.append("|---|---|---|---|---|---|---|")
            for r in rows:
                j = np.array(r["J_rel"])
                out.append(
                    f"| {r['leg_k_n_m']:g} | {r.get('window_s', results['config']['window_s']) * 1e3:g} | "
                    f"{r.get('dt_s', results['config']['dt_s']) * 1e3:g} | {r['cond_J_rel']:.1f} | {r['e_sim']:.3f} | "
                    f"{np.linalg.norm(j[:, 0]):.4f} | {np.linalg.norm(j[:, 1]):.4f} |"
                )
    for name in ("identification", "identification_0p5mm", "identification_all_samples"):
        ident = results.get(name)
        if not ident:
            continue
        c = ident["config"]
        out += [
            "",
            f"{name}: truth kd = {c['true_kd_ns_m']:g} N s/m (e_closed_form = {ident['e_true']:.3f}), "
            f"m_b = {c['true_body_mass_kg']:g} kg; guess kd = {c['guess_kd_ns_m']:g}, "
            f"m_b = {c['guess_body_mass_kg']:g}; "
            f"v_td = {c['v_td_m_s']:g} m/s, {c['duration_s'] * 1e3:g} ms, noise {c['noise_m'] * 1e3:g} mm; "
            f"CRLB rel. std kd {ident['crlb_rel_std']['kd']:.2%}, m_b {ident['crlb_rel_std']['m_b']:.3%}",
            "",
            "| seed | kd_hat | rel err kd | m_b_hat [kg] | rel err m_b | evaluations | time [s] |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ident["runs"]:
            out.append(
                f"| {r['seed']} | {r['kd_hat']:.4f} | {r['rel_err_kd']:+.2%} | {r['m_b_hat']:.5f} | "
                f"{r['rel_err_m_b']:+.3%} | {r['evaluations']} | {r['time_s']:.1f} |"
            )
    diag = results.get("diagnostics")
    if diag:
        out += ["", "diagnostics, finite-difference step study (J_xi entries):", ""]
        out.append("| k [N/m] | v_td | param | entry | tape | FD 2.5 % | FD 5 % | cubic fit +-10 % |")
        out.append("|---|---|---|---|---|---|---|---|")
        for e in diag["fd_steps"]:
            for name in ("vz_b", "qd_leg"):
                d = e[name]
                out.append(
                    f"| {e['leg_k_n_m']:g} | {e['v_td_m_s']:g} | {e['param']} | {name} | {d['tape']:+.5f} | "
                    f"{d['fd_2.5pct']:+.5f} | {d['fd_5pct']:+.5f} | {d['cubic_fit']:+.5f} |"
                )
        vz = ", ".join(f"{v:+.4f}" for v in diag["foot_vz_k3000_v0p5"])
        out += ["", f"foot vz [m/s] per step, k = 3000 N/m, v_td = 0.5 m/s: {vz}"]
        db = diag["double_backward"]
        out += [
            "",
            f"double backward, d qd_leg / d m_b after 2 steps: first {db['dqd_leg_dm_b_first']:.5f}, "
            f"second {db['dqd_leg_dm_b_second']:.5f}, FD {db['dqd_leg_dm_b_fd']:.5f}",
            "",
            "| kd | " + " | ".join(f"{r['kd']:g}" for r in diag["loss_steps"]) + " |",
            "|---" * (len(diag["loss_steps"]) + 1) + "|",
            "| NLL/sample, all samples | " + " | ".join(f"{r['nll_all']:.4f}" for r in diag["loss_steps"]) + " |",
            "| NLL/sample, foot cut | " + " | ".join(f"{r['nll_cut']:.4f}" for r in diag["loss_steps"]) + " |",
        ]
    return "\n".join(out) + "\n"


FIGURE_NAMES = ("sensitivity_condition.png", "sensitivity_gradcheck.png", "sensitivity_identification.png")
"""What :func:`make_figures` writes into the figure folder."""


DEFAULT_OUT = REPO_ROOT / "out" / "sensitivity"
"""Default outputs (a smoke run never replaces the committed docs/sensitivity.json and docs/figures/)."""
