"""Shared test setup: one Warp kernel cache for the whole run, CPU device, quiet Warp."""

import os
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".cache" / "warp"))

from hopnewton import quiet_warp  # noqa: E402

quiet_warp()
