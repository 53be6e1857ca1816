"""What a record says about the machine and the code that made it: the commit (:func:`commit_state`,
:func:`git_commit`) and the device's name (:func:`device_name`). Training's record.json, the benchmark's meta and the
sweep read them from here."""

from __future__ import annotations

import os
import platform
import subprocess

from hopnewton import REPO_ROOT


def _git(*args: str) -> str | None:
    """``git <args>`` in the checkout: its stripped stdout, or None when git is missing, fails or takes over 10 s."""
    try:
        out = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def commit_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the code that runs. $HOPNEWTON_COMMIT when set, dirty unknown (None): a GPU host gets a
    copy of the working tree whose .git (if any) is not this checkout's, so the caller names the commit in the
    variable (seen: the copy's own .git reported the session's first commit). Else the checkout's HEAD and whether
    tracked files differ from it; None for what git does not answer."""
    if os.environ.get("HOPNEWTON_COMMIT"):
        return os.environ["HOPNEWTON_COMMIT"], None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return _git("rev-parse", "HEAD"), (bool(status) if status is not None else None)


def git_commit() -> str:
    """:func:`commit_state` as one string: $HOPNEWTON_COMMIT, or HEAD (with ``-dirty`` for uncommitted changes), or
    ``unknown`` when git does not answer."""
    commit, dirty = commit_state()
    if commit is None or (dirty is None and not os.environ.get("HOPNEWTON_COMMIT")):
        return "unknown"
    return commit + ("-dirty" if dirty else "")


def device_name(device: str) -> str:
    """A torch/Warp device by name: the GPU's (e.g. "NVIDIA H100 80GB HBM3"), or ``cpu (<processor>, <N> cores)``."""
    if device.startswith("cuda"):
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"
