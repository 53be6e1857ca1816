"""Output paths of the scripts, checked before any work: creatable, writable, and not silently overwritten.

A script calls :func:`check_output_dir` / :func:`check_output_file` for each of its outputs right after parsing
its arguments. Nothing is created here (a refused run leaves no trace); the script creates its folders when it
writes. Results already there are kept unless the user passes ``--overwrite``: an existing output file, or an
output folder that is not empty, is refused with one line (:class:`OutputError`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be written, or holds results and ``--overwrite`` was not given (exit status 2)."""


def _check_creatable(path: Path, flag: str) -> None:
    """``path`` does not exist: its nearest existing ancestor must be a writable folder."""
    probe = path.parent
    while not probe.exists():
        if probe == probe.parent:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"cannot create {flag} {path}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"cannot create {flag} {path}: {probe} is not writable")


def check_output_dir(path: str | Path, overwrite: bool = False, flag: str = "--out") -> Path:
    """An output folder: absent and creatable, or an (empty, unless ``overwrite``) writable folder."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise OutputError(f"{flag} {path} is a file, not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {path} is not writable")
        if not overwrite and any(path.iterdir()):
            raise OutputError(f"{flag} {path} is not empty; pass --overwrite to write into it, or pick another folder")
    else:
        _check_creatable(path, flag)
    return path


def check_output_file(path: str | Path, overwrite: bool = False, flag: str = "--out") -> Path:
    """An output file: absent and creatable, or (with ``overwrite``) an existing writable file."""
    path = Path(path)
    if path.exists():
        if path.is_dir():
            raise OutputError(f"{flag} {path} is a folder, not a file")
        if not overwrite:
            raise OutputError(f"{flag} {path} exists; pass --overwrite to replace it, or pick another name")
        if not os.access(path, os.W_OK):
            raise OutputError(f"{flag} {path} is not writable")
    else:
        _check_creatable(path, flag)
    return path


def fresh_dir(base: str | Path) -> Path:
    """``base/<YYYY-mm-dd_HH-MM-SS>`` (``_2``, ``_3``, ... when taken): a script's default output folder, so that a
    run without ``--out`` never meets the results of an earlier one. Nothing is created here."""
    base = Path(base)
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
    path, k = base / stamp, 2
    while path.exists():
        path, k = base / f"{stamp}_{k}", k + 1
    return path
