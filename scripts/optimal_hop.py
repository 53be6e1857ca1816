"""The power floor of a periodic hop, found by differentiating through the simulator (issue 17).

    python scripts/optimal_hop.py --vx 1.5 --z 0.4            # one command: floor, MuJoCo replay, figure
    python scripts/optimal_hop.py --grid --out out/optimal     # the command grid, floor.json

See docs/OPTIMAL.md for the method and the results, hopnewton/tools/optimal/ for the options.
"""

import os
import sys
from pathlib import Path

# Before Warp is imported: the repository's kernel cache.
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".cache" / "warp"))

from hopnewton.tools.optimal.optimal_hop import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
