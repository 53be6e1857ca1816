"""rsl-rl's runner and logger, extended by subclassing: one progress line per iteration, a per-iteration history,
and a time limit. Imported only when a run starts (it imports torch and rsl-rl)."""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path

from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from hopnewton.env.metric_names import METRIC_NAMES, log_key


class TimeUp(Exception):
    """Raised after the iteration that crossed the time limit; the run then saves and exports as usual."""


class ProgressLogger(Logger):
    """rsl-rl's Logger (TensorBoard and the rest unchanged) printing one line per iteration instead of its
    console block, keeping a per-iteration history (``progress.csv``) and ending the run after the iteration
    that crosses the time limit."""

    def __init__(self, *args, total_iterations: int, time_limit_s=None, start: int = 0, prior_rows=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.start = start
        self.time_limit_s = time_limit_s
        self.total = total_iterations
        """Iterations of this call (a resumed training: those left after ``start``)."""
        self.samples = self.num_envs * self.cfg["num_steps_per_env"] * self.gpu_world_size  # all ranks
        self.t0 = time.time()
        self.done = 0
        self.history: list[dict] = [dict(r) for r in prior_rows]
        """One row per iteration of the whole training: an earlier part's rows (``prior_rows``, progress.csv) first."""
        last = self.history[-1] if self.history else {}
        self.offset_s, self.offset_steps = float(last.get("wall_s", 0.0)), int(float(last.get("env_steps", 0)))

    def _extra(self, key: str) -> float | None:
        import torch

        vals = [e[key] for e in self.ep_extras if key in e]
        vals = [v.reshape(-1).float().cpu() for v in vals if isinstance(v, torch.Tensor) and v.numel()]
        return float(torch.cat(vals).mean()) if vals else None

    def log(self, it, start_it, total_it, collect_time, learn_time, *args, **kw):
        import statistics

        metrics = {name: self._extra(log_key(name)) for name in METRIC_NAMES}
        vx_max = self._extra("Curriculum/vx_cmd_max")
        waste_scale = self._extra("Curriculum/waste_scale")
        rew = self.rewbuffer
        mean_reward = statistics.mean(rew) if len(rew) else None
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(it, start_it, total_it, collect_time, learn_time, *args, **kw)
        self.progress(it, collect_time, learn_time, mean_reward, metrics, vx_max, waste_scale)

    def progress(self, it, collect_time, learn_time, mean_reward, metrics: dict, vx_max=None, waste_scale=None):
        """One history row and one printed line; raises TimeUp after the iteration that crosses the limit.
        ``metrics``: the iteration's mean of each episode metric (``METRIC_NAMES``; None where no episode ended)."""
        self.done += 1
        elapsed = time.time() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        row = {"iteration": it + 1, "wall_s": round(self.offset_s + elapsed, 3)}
        row["env_steps"] = self.offset_steps + self.done * self.samples
        row.update(mean_reward=mean_reward, **{name: metrics[name] for name in METRIC_NAMES}, vx_cmd_max=vx_max)
        if waste_scale is not None:  # the energy curriculum's factor on w_waste, in runs that use it
            row["waste_scale"] = waste_scale
        self.history.append(row)

        def fmt(v, f):
            return "-" if v is None else format(v, f)

        if not self.disable_logs:  # rank 0 only under torchrun
            m = metrics
            print(
                f"it {it + 1:>5}/{self.start + self.total} | {self.samples / (collect_time + learn_time):>8.0f} "
                f"steps/s (learn {100 * learn_time / (collect_time + learn_time):.0f}%) | reward "
                f"{fmt(mean_reward, '8.2f')} | power {fmt(m['power_w'], '.2f')} W | vx err "
                f"{fmt(m['vx_error'], '.2f')} m/s | apex err {fmt(m['apex_error'], '.3f')} m | contact "
                f"{fmt(m['contact_fraction'], '.2f')} | v_x,cmd <= {fmt(vx_max, '.2f')} | ETA {eta / 60:.1f} min",
                flush=True,
            )
        if self.time_limit_s is not None and self._time_up(elapsed > self.time_limit_s and self.done < self.total):
            if not self.disable_logs:
                print(f"[hopnewton] time limit {self.time_limit_s:.0f} s reached after {self.done} iterations")
            raise TimeUp

    def _time_up(self, local: bool) -> bool:
        """Rank 0's decision on every rank (the ranks' clocks differ; one rank stopping alone would leave the
        others waiting in the gradient all-reduce)."""
        if self.gpu_world_size == 1:
            return local
        import torch
        import torch.distributed as dist

        flag = torch.tensor([1 if local else 0], device=self.device)
        dist.broadcast(flag, src=0)
        return bool(flag.item())

    def write_csv(self, path: Path) -> None:
        """The per-iteration history (wall-clock, env-steps, episode metrics) as CSV."""
        import csv

        if not self.history:
            return
        with path.open("w", newline="") as f:
            columns = dict.fromkeys(key for row in self.history for key in row)  # an earlier part may lack some
            writer = csv.DictWriter(f, fieldnames=list(columns))
            writer.writeheader()
            writer.writerows(self.history)


class HopRunner(OnPolicyRunner):
    """rsl-rl's OnPolicyRunner with a ProgressLogger (``progress``: its keyword arguments; None keeps rsl-rl's
    own Logger, e.g. for a runner that only loads a checkpoint). Its checkpoints also carry the env's command
    curriculum level (rsl-rl's ``infos``), which a full ``load`` (a resume) restores."""

    def save(self, path: str, infos: dict | None = None) -> None:
        super().save(path, {**(infos or {}), "curriculum": self.env.curriculum.state_dict()})

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        infos = super().load(path, load_cfg=load_cfg, strict=strict, map_location=map_location)
        if load_cfg is None and isinstance(infos, dict) and "curriculum" in infos:  # not a weights-only start
            self.env.curriculum.load_state_dict(infos["curriculum"])
        return infos

    def __init__(self, env, train_cfg: dict, log_dir: str | None, device: str, progress: dict | None = None):
        super().__init__(env, train_cfg, log_dir, device)
        if progress is not None:
            self.logger = self.make_logger(ProgressLogger, **progress)

    def make_logger(self, cls: type[Logger], **kwargs) -> Logger:
        """A logger of class ``cls`` (a subclass of rsl-rl's) built as rsl-rl builds its own, plus ``kwargs``."""
        return cls(
            log_dir=self.logger.log_dir,
            cfg=self.cfg,
            env_cfg=self.env.cfg,
            num_envs=self.env.num_envs,
            is_distributed=self.is_distributed,
            gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank,
            device=self.device,
            **kwargs,
        )


class TimingLogger(Logger):
    """rsl-rl's Logger (its bookkeeping and TensorBoard writes unchanged, so they are timed as in training) that
    prints nothing and keeps each iteration's (collection, update) seconds as rsl-rl's ``learn`` measured them.
    ``sync`` (e.g. a device synchronize) runs after each step's bookkeeping, so that the collection time holds the
    device work of the step; the update ends synchronized already (PPO reads its losses with ``.item()``)."""

    def __init__(self, *args, sync=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.sync = sync
        self.times: list[tuple[float, float]] = []

    def process_env_step(self, *args, **kwargs) -> None:
        super().process_env_step(*args, **kwargs)
        if self.sync is not None:
            self.sync()

    def log(self, it, start_it, total_it, collect_time, learn_time, *args, **kwargs) -> None:
        self.times.append((collect_time, learn_time))
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(it, start_it, total_it, collect_time, learn_time, *args, **kwargs)


class TimingRunner(HopRunner):
    """The benchmark's runner: rsl-rl's own ``learn`` loop with a :class:`TimingLogger` (``logger.times``)."""

    def __init__(self, env, train_cfg: dict, log_dir: str, device: str, sync=None):
        super().__init__(env, train_cfg, log_dir, device)
        self.logger = self.make_logger(TimingLogger, sync=sync)
