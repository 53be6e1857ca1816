"""What a benchmark run measures: the layers, the defaults per device, and ``BenchConfig``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

CUDA_NUM_ENVS = (1024, 4096, 16384, 65536)


CPU_NUM_ENVS = (16, 64, 256)


QUICK_CPU_NUM_ENVS = (4, 16)


MEASUREMENTS: dict[str, str] = {
    "mjwarp_step": "mujoco_warp.step only",
    "solver_step": "SolverMuJoCo.step (Newton push/pull)",
    "sim_step": "HopperSim.step (+ rotor wrench, readouts)",
    "env_graph": "HopEnv device step (graph replay)",
    "env_step": "HopEnv.step (VecEnv API)",
    "train": "PPO iteration (collect + update)",
}


RAW = "mjwarp_step"


GROUPS: dict[str, tuple[str, ...]] = {
    "physics": ("mjwarp_step", "solver_step", "sim_step"),
    "env": ("env_graph", "env_step"),
    "train": ("train",),
    "mujoco-c": (),
}


DEFAULT_SWEEP: tuple[dict, ...] = (
    {},
    {"iterations": 10, "ls_iterations": 10},
    {"iterations": 1, "ls_iterations": 4},
    {"cone": "elliptic"},
    {"integrator": "euler"},
)
"""Option sets of ``--sweep-options``, each used as is (not merged with ``--solver-options``).
{} is Newton's defaults."""


MUJOCO_C_BYTES_PER_SUBSTEP = 256
"""Host bytes of one rollout's recorded MuJoCo C state per physics step (~30 float64)."""


class BenchmarkError(ValueError):
    """A user error (bad option): printed as one line, exit status 2."""


@dataclass
class BenchConfig:
    """What to measure and how often. Counts are control steps (one = ``substeps`` physics steps)."""

    device: str
    """Warp/torch device, "cpu" or "cuda:K"."""
    num_envs: tuple[int, ...]
    """Numbers of envs (worlds) of the main table."""
    out_dir: Path
    """Where benchmark.json, benchmark.md and throughput.png go."""
    steps: int = 50
    """Control steps per timed repeat."""
    repeats: int = 5
    """Timed repeats per measurement; rows report the median."""
    warmup: int = 5
    """Untimed control steps before each measurement (after graph capture)."""
    train_iterations: int = 3
    """Timed PPO iterations (after one untimed warm-up iteration)."""
    task: str = "hop_forward"
    """Task whose env and PPO configs are used."""
    solver_options: dict = field(default_factory=dict)
    """SimConfig.solver_options (SolverMuJoCo keyword arguments) for every measurement of the main table."""
    actions: str = "random"
    """"random" (uniform in [-1, 1], fixed per env) or "zero" (throttle 0.5) actions for the env rows."""
    use_graph: bool = True
    """Capture every timed step as a Warp graph (False: eager launches, for comparison)."""
    skip: tuple[str, ...] = ()
    """Groups of GROUPS left out."""
    sweep: bool = False
    """Also time each option set of ``sweep_sets`` at ``sweep_num_envs`` envs."""
    sweep_num_envs: int = 4096
    sweep_sets: tuple[dict, ...] = DEFAULT_SWEEP
    profile: bool = False
    """Per-kernel device times of one eager env step (CUDA only)."""
    profile_num_envs: int = 4096
    mujoco_c_batch: int = 128
    """Rollouts per MuJoCo C measurement (spread over the threads)."""
    mujoco_c_threads: int = 0
    """Threads of the 'all cores' MuJoCo C row; 0 = the cores this process may use."""
    seed: int = 0
    overwrite: bool = False
    """Write into a non-empty ``out_dir`` (replacing its benchmark files); without it such a folder is refused."""
    argv: list[str] = field(default_factory=list)

    def __post_init__(self):
        for name in ("steps", "repeats", "train_iterations", "sweep_num_envs", "profile_num_envs", "mujoco_c_batch"):
            if getattr(self, name) <= 0:
                raise BenchmarkError(f"{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if self.warmup < 0:
            raise BenchmarkError(f"warmup must be >= 0, got {self.warmup}")
        if not self.num_envs or min(self.num_envs) <= 0:
            raise BenchmarkError(f"num-envs must be positive integers, got {list(self.num_envs)}")
        if self.actions not in ("random", "zero"):
            raise BenchmarkError(f"actions must be 'random' or 'zero', got {self.actions!r}")
        unknown = set(self.skip) - set(GROUPS)
        if unknown:
            raise BenchmarkError(f"unknown --skip group(s) {sorted(unknown)}; choose from {list(GROUPS)}")
        if not isinstance(self.solver_options, dict):
            raise BenchmarkError("solver options must be a JSON object")
        if not all(isinstance(s, dict) for s in self.sweep_sets):
            raise BenchmarkError("sweep sets must be a JSON list of objects")

    def check_resources(self) -> None:
        """The task exists, and the largest env of each kind (with its PPO runner) fits the device; BenchmarkError."""
        import tasks
        from hopnewton.physics.sim import SimConfig
        from hopnewton.util.limits import PPO_BYTES_PER_ENV_STEP, ResourceError, check_num_envs

        try:
            _, ppo_cfg = tasks.load(self.task)
        except tasks.UnknownTaskError as exc:
            raise BenchmarkError(str(exc)) from None
        n = max(self.num_envs)
        ppo = n * int(ppo_cfg["num_steps_per_env"]) * PPO_BYTES_PER_ENV_STEP if self.enabled("train") else 0
        mjc = self.mujoco_c_batch * self.steps * SimConfig().substeps * MUJOCO_C_BYTES_PER_SUBSTEP
        sizes = [("--num-envs", n, ppo, 0 if "mujoco-c" in self.skip else mjc)]
        if self.sweep:
            sizes.append(("--sweep-num-envs", self.sweep_num_envs, 0, 0))
        if self.profile:
            sizes.append(("--profile-num-envs", self.profile_num_envs, 0, 0))
        try:
            for label, num_envs, extra, host in sizes:
                check_num_envs(num_envs, self.device, extra_bytes=extra, host_bytes=host, label=label)
        except ResourceError as exc:
            raise BenchmarkError(str(exc)) from None

    def enabled(self, measurement: str) -> bool:
        return not any(measurement in GROUPS[g] for g in self.skip)
