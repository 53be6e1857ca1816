"""Shared test setup: one Warp kernel cache for the whole run, CPU device, quiet Warp."""

import os
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".cache" / "warp"))

import warp as wp  # noqa: E402

wp.config.quiet = True
