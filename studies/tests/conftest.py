"""tests/conftest.py's setup for the studies' tests: one Warp kernel cache for the whole run, quiet Warp."""

import os

from hopnewton import REPO_ROOT, quiet_warp

os.environ.setdefault("WARP_CACHE_PATH", str(REPO_ROOT / ".cache" / "warp"))
quiet_warp()
