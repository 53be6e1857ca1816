"""Plot one rotor's power and efficiency against rotor speed (hopnewton.physics.motor, Table I parameters).

python scripts/plot_motor.py            # writes docs/motor_efficiency.png
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hopnewton import REPO_ROOT  # noqa: E402
from hopnewton.physics.motor import MotorConfig, efficiency_peak, motor_power, motor_power_from_omega  # noqa: E402
from hopnewton.util.cli import parse  # noqa: E402
from hopnewton.util.outputs import OutputError, check_output_file, fresh_dir  # noqa: E402


@dataclass
class PlotMotorArgs:
    """Plot one rotor's power and efficiency against rotor speed (hopnewton.physics.motor, Table I parameters)."""

    out: Path | None = None
    """Figure (default: a new out/motor/<time>/motor_efficiency.png; the committed one:
    --out docs/motor_efficiency.png --overwrite)."""
    overwrite: bool = False
    """Replace --out if it exists."""
    mass_kg: float = 0.099
    """Robot mass for the hover point [kg] (Table I)."""
    g: float = 9.81
    """Gravity [m/s^2]."""
    dpi: int = 120
    """Resolution of the figure [dots per inch]."""


def main() -> None:
    args = parse(PlotMotorArgs)
    args.out = args.out or fresh_dir(REPO_ROOT / "out" / "motor") / "motor_efficiency.png"
    try:
        check_output_file(args.out, args.overwrite, "--out")
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None

    cfg = MotorConfig()
    curve = motor_power_from_omega(np.linspace(0.0, cfg.omega_max, 733), cfg)
    hover = {k: float(v) for k, v in motor_power(args.mass_kg * args.g / 4.0, cfg).items()}
    peak = efficiency_peak(cfg)

    fig, (ax_p, ax_eta) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 6.0))
    ax_p.plot(curve["omega"], curve["p_elec"], label=r"$P_{elec}$ (eq. 3)")
    ax_p.plot(curve["omega"], curve["p_mech"], label=r"$P_{mech} = K_m \omega^3$")
    ax_p.plot(curve["omega"], curve["p_waste"], label=r"$P_{waste} = P_{elec} - P_{mech}$")
    ax_p.set_ylabel("power per rotor [W]")
    ax_p.legend(loc="upper left")
    ax_eta.plot(curve["omega"], curve["efficiency"], color="k")
    ax_eta.set_ylabel(r"$\eta = P_{mech} / P_{elec}$")
    ax_eta.set_xlabel(r"rotor speed $\omega$ [rad/s]")
    ax_eta.set_ylim(0.0, 0.75)

    marks = (
        (
            hover,
            "tab:red",
            f"hover ({args.mass_kg * 1e3:.0f} g): {hover['omega']:.0f} rad/s, "
            f"{hover['p_elec']:.3f} W/rotor, 4x = {4 * hover['p_elec']:.2f} W, $\\eta$ = {hover['efficiency']:.3f}",
        ),
        (
            peak,
            "tab:green",
            f"max $\\eta$ = {peak['efficiency']:.4f} at {peak['omega']:.1f} rad/s, "
            f"F = {peak['thrust']:.4f} N (u = {peak['throttle']:.3f})",
        ),
    )
    for point, color, label in marks:
        for ax in (ax_p, ax_eta):
            ax.axvline(point["omega"], color=color, ls="--", lw=1)
        ax_eta.plot(point["omega"], point["efficiency"], "o", color=color, label=label)
    ax_eta.legend(loc="lower center", fontsize=8)

    thrust_axis = ax_p.secondary_xaxis(
        "top", functions=(lambda w: cfg.k_f * np.square(w), lambda f: np.sqrt(np.clip(f, 0.0, None) / cfg.k_f))
    )
    thrust_axis.set_xlabel("thrust per rotor [N]")
    thrust_axis.set_xticks(np.round(np.linspace(0.0, cfg.f_max_n, 5)[1:], 2))
    for ax in (ax_p, ax_eta):
        ax.grid(alpha=0.3)
        ax.set_xlim(0.0, cfg.omega_max)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=args.dpi)
    print(f"hover: {hover['omega']:.1f} rad/s, {hover['p_elec']:.4f} W/rotor, {4 * hover['p_elec']:.3f} W total")
    print(f"max efficiency {peak['efficiency']:.4f} at {peak['omega']:.1f} rad/s, {peak['thrust']:.4f} N")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
