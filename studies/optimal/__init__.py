"""The optimized hop (``hopnewton.tools.optimal``, the power floor) held in MuJoCo under feedback: the stride
controller (``closed_loop``), MuJoCo's own fixed point and the LQR around it (``fixed_point``), each hop planned in
MuJoCo (``shooting``), their CLI (``hold``), and the drivers behind docs/optimal_logs/ (``drivers``, ``restore``).
docs/OPTIMAL.md gives the results; studies/README.md the command behind each log."""

from hopnewton import REPO_ROOT

LOGS = REPO_ROOT / "docs" / "optimal_logs"
"""Where the drivers' logs and records are kept (the drivers write their JSON records under it)."""
