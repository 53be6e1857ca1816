"""Differentiable impact sensitivity (paper Sec. II-A, eq. (1)) and gradient-based identification.

The paper states the touchdown reset map as a saltation matrix

    qdot+ = Delta(q, xi) qdot-,   Delta = I - M^-1 J_c^T Lambda (I + E) J_c,   E = diag(e, 0, 0),

with xi = [e, m] (restitution, robot mass), and claims that J_xi = d qdot+ / d xi becomes
ill-conditioned as the leg stiffens. This module measures J_xi in a differentiable Newton
simulation of the USD hopper and compares it with central finite differences and with eq. (1).

Simulator: ``SolverFeatherstone`` (generalized coordinates, so qdot is the paper's 7-vector) with
Warp's ``wp.Tape``, penalty contacts from a ``CollisionPipeline`` run on every step inside the tape
(explicit broad phase, the foot-sphere / ground pair only), time step ``dt_s`` (0.25 ms default).

Coordinates (Newton's FREE + PRISMATIC joint velocity, all world frame, zero tilt):
    qdot = [v_body (3) m/s, omega_body (3) rad/s, qdot_leg m/s]
where v_body is the COM velocity of the 0.089 kg body (not of body + foot) and qdot_leg is the
leg *compression* rate (q > 0 shortens the leg), so qdot_leg = -dl_s/dt in the paper's notation.

The contact parameter. Newton's penalty law between the foot sphere and the ground is
    f_n = -ke d - kd min(v_n, 0)        (d < 0 penetration [m], v_n normal velocity [m/s]),
a linear spring with a damper that acts only while the foot is still approaching. For an isolated
mass m_f this law has the exact, speed-independent restitution
    e(zeta) = exp(-zeta / sqrt(1 - zeta^2) * atan2(sqrt(1 - zeta^2), zeta)),  zeta = kd / (2 sqrt(ke m_f))
(compression is a damped oscillation to the deepest point; the undamped rebound returns omega*x_max).
We differentiate the contact damping ``kd`` [N s/m] (one value shared by foot and ground, so the
pair average Newton forms equals it) and map it to ``e`` with this formula (``restitution_from_kd``).
The mass parameter is the body mass m_b = ``model.body_mass[body]`` [kg] (the 10 g foot held
fixed, body inertia held fixed: the drop is vertical, so inertia does not enter).

qdot+ is the generalized velocity a fixed window ``window_s`` (3 ms) after touchdown. The run
starts at touchdown (foot sphere tangent to the ground, qdot- = [0, 0, -v_td, 0, 0, 0, 0]): the
preceding free fall is independent of (kd, m_b), so touchdown time and qdot- do not depend on xi.
3 ms is the isolated-foot contact duration at the nominal kd (2.8 ms), rounded up to whole steps.

The identification (``identify``) fits (kd, m_b) to noisy body and foot heights of a simulated
touchdown-and-stance trajectory by L-BFGS on the log-parameters, with gradients from the tape.
"""

from hopnewton.tools.sensitivity.cli import SensitivityArgs, SensitivityError, check_outputs, main, parse_args  # noqa: F401
from hopnewton.tools.sensitivity.contact import (  # noqa: F401
    HopperInertia,
    condition_number,
    damping_ratio,
    drestitution_dkd,
    isolated_contact_duration,
    restitution_from_kd,
    restitution_from_zeta,
    saltation_jacobian,
    saltation_matrix,
    saltation_terms,
)
from hopnewton.tools.sensitivity.identify import (  # noqa: F401
    HeightFit,
    IdentConfig,
    foot_flight_weights,
    height_crlb,
    height_loss_kernel,
    height_loss_np,
    height_residual_sq,
    identify,
)
from hopnewton.tools.sensitivity.study import (  # noqa: F401
    DEFAULT_OUT,
    FIGURE_NAMES,
    FULL,
    QUICK,
    diagnostics,
    make_figures,
    markdown_tables,
    run_study,
)
from hopnewton.tools.sensitivity.touchdown import (  # noqa: F401
    BODY_PATH,
    FOOT_COLLIDER_PATH,
    FOOT_PATH,
    LEG_DOF,
    QDOT_NAMES,
    ImpactConfig,
    TouchdownSim,
    impact_point,
    impact_sweep,
    leg_spring_check,
)
