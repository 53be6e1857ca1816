"""Throughput benchmark behind ``scripts/benchmark.py``: from raw mujoco_warp up to a PPO iteration.

For each number of envs N, one :class:`hopnewton.env.env.HopEnv` is built and these are timed on it,
each graph-captured (Warp graphs, CUDA and CPU) unless ``--no-graph``:

===============  ===============================================================================
``mjwarp_step``  ``mujoco_warp.step(m, d)`` x substeps on the env's own ``solver.mjw_model`` /
                 ``mjw_data``: the ceiling for anything built on Newton + mujoco_warp
``solver_step``  ``SolverMuJoCo.step`` x substeps: Newton's push (state -> mjw_data) and pull
``sim_step``     ``HopperSim.step``: + the rotor wrench and readout kernels of every substep
``env_graph``    the env's whole device step (motor, substeps, rewards, terminations, resets,
                 observations), graph replay only
``env_step``     ``HopEnv.step(actions)``: the rsl-rl VecEnv call (+ torch copies, episode log)
``train``        one rsl-rl ``OnPolicyRunner.learn`` iteration at the task's PPO config
                 (num_steps_per_env env steps + the PPO update), split into collect and update
===============  ===============================================================================

The paper's engine, MuJoCo C, steps the same compiled model (``solver.mj_model``, the template
world Newton hands to mujoco_warp) through ``mujoco.rollout`` on one core and on every core, from
the env's world states and with the same applied body wrenches the raw GPU rows keep applying.

One env-step is one control step: ``substeps`` (10) physics steps of 1 ms. Times are wall-clock
with the device synchronized before and after each repeat of ``steps`` control steps, warm-up
excluded; a row reports the median over the repeats. A failing measurement (out of memory at
large N, say) becomes a row with an ``error`` and the run goes on; the exit status is then 1. Bad
options (an unknown task or device, a size that cannot fit: :func:`hopnewton.util.limits.check_num_envs`,
an output folder that cannot be written or already holds results) are refused before anything runs,
with one line and exit status 2. The outputs go to a new ``out/benchmarks/<device-name>/<time>/`` unless ``--out``
names another folder (the committed results: ``--out docs/benchmarks/<device-name> --overwrite``).
``benchmark.json`` is rewritten after each N (so a killed run keeps what it measured); ``benchmark.md``
and ``throughput.png`` at the end.
"""

from hopnewton.tools.benchmark.cli import main, parse_args, run_benchmark  # noqa: F401
from hopnewton.tools.benchmark.config import GROUPS, MEASUREMENTS, RAW, BenchConfig, BenchmarkError  # noqa: F401
from hopnewton.tools.benchmark.measure import CONTAINS, measure_num_envs  # noqa: F401
from hopnewton.tools.benchmark.report import containment, write_markdown  # noqa: F401
