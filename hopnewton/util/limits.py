"""Does a run of ``num_envs`` envs fit this machine? One estimate, checked before anything is built.

The estimate is linear in the number of envs: ``ENV_BYTES_PER_ENV`` of Warp arrays per env on the env's device
(the Newton model, the mujoco_warp data, the states and the env's buffers: 25.6 kB per env at every N from 16
to 65,536, on an H100 and on the CPU, docs/PERFORMANCE.md's arrays/env), plus what the caller adds on the same
device (``extra_bytes``, e.g. PPO's rollout storage) and on the host (``host_bytes``, e.g. an evaluation's
recording of every step). It is compared with the free memory of a CUDA device (``torch.cuda.mem_get_info``)
and with the host's physical memory (``SC_PHYS_PAGES * SC_PAGE_SIZE``, or the cgroup's limit when lower); on
the CPU device everything counts against the host. A size that does not fit is refused with one line
(:class:`ResourceError`), instead of a MemoryError or an OOM kill half-way through.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

ENV_BYTES_PER_ENV = 26_000
"""Device bytes of one env's Warp arrays [B] (measured 25.6 kB, docs/PERFORMANCE.md)."""
PPO_BYTES_PER_ENV_STEP = 3_000
"""Device bytes of an rsl-rl PPO runner per env and rollout step (``num_steps_per_env``): its rollout storage
and the update's minibatches (measured 73 kB per env at 24 steps and 1,024 envs on an H100, the benchmark's
train row); pass ``num_envs * num_steps_per_env * PPO_BYTES_PER_ENV_STEP`` as ``extra_bytes`` for a training run."""
MAX_NUM_ENVS = 2**31 - 1
"""Warp launches over envs take int32 thread indices."""


class ResourceError(ValueError):
    """A size the machine cannot hold, or a device it does not have: printed as one line, exit status 2."""


def format_bytes(n: float) -> str:
    """``26000`` -> ``"26 kB"``, ``2.6e13`` -> ``"26 TB"`` (decimal units)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(n) >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def host_memory_bytes() -> int | None:
    """Physical memory of this host [B], or the cgroup (container) limit when that is lower; None if unknown."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = None
    for limit_file in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit_file).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and (total is None or int(text) < total):
            total = int(text)
        break
    return total


def cuda_free_bytes(device: str) -> int:
    """Free memory of CUDA device ``device`` ("cuda" or "cuda:K") [B]; ResourceError if there is no such device
    (torch and Warp must both see it)."""
    import torch
    import warp as wp

    m = re.fullmatch(r"cuda(?::(\d+))?", device)
    if m is None:
        raise ResourceError(f"unknown device '{device}': use cpu or cuda:K")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = int(m.group(1) or 0)
    if index >= count or not wp.is_cuda_available():
        raise ResourceError(f"device {device} is not available here ({count} CUDA device(s) seen by torch): use cpu")
    free, _total = torch.cuda.mem_get_info(torch.device("cuda", index))
    return int(free)


def check_num_envs(
    num_envs: int, device: str, extra_bytes: int = 0, host_bytes: int = 0, label: str = "--num-envs"
) -> int:
    """Refuse (:class:`ResourceError`, one line) a ``num_envs`` that is not a positive int32 or does not fit.

    Args:
        num_envs: envs of the run.
        device: "cpu", "cuda" or "cuda:K" (any other name is refused).
        extra_bytes: bytes the caller allocates on ``device`` besides the env (e.g. rollout storage) [B].
        host_bytes: bytes the caller allocates in host memory (e.g. recorded trajectories) [B].
        label: how the message names the size ("--num-envs", "--sweep-num-envs", ...).

    Returns the estimated bytes on ``device`` (env + extra_bytes).
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or not 0 < num_envs <= MAX_NUM_ENVS:
        raise ResourceError(f"{label} must be an integer in [1, 2^31 - 1], got {num_envs!r}")
    device_bytes = num_envs * ENV_BYTES_PER_ENV + int(extra_bytes)
    host = host_memory_bytes()
    what = f"{label} {num_envs} needs about"
    per_env = f"{format_bytes(ENV_BYTES_PER_ENV)} per env"
    if device == "cpu":
        need = device_bytes + int(host_bytes)
        if host is not None and need > host:
            extra = f" + {format_bytes(extra_bytes + host_bytes)}" if extra_bytes + host_bytes else ""
            raise ResourceError(
                f"{what} {format_bytes(need)} of memory ({per_env}{extra}), more than this machine's "
                f"{format_bytes(host)}"
            )
        return device_bytes
    if not device.startswith("cuda"):
        raise ResourceError(f"unknown device '{device}': use cpu or cuda:K")
    free = cuda_free_bytes(device)
    if device_bytes > free:
        extra = f" + {format_bytes(extra_bytes)}" if extra_bytes else ""
        raise ResourceError(
            f"{what} {format_bytes(device_bytes)} on {device} ({per_env}{extra}), more than its "
            f"{format_bytes(free)} free"
        )
    if host is not None and host_bytes > host:
        raise ResourceError(
            f"{what} {format_bytes(host_bytes)} of host memory, more than this machine's {format_bytes(host)}"
        )
    return device_bytes
