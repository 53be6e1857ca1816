"""Impact sensitivity J_xi = d qdot+/d(kd, m_b) of the hopper (paper eq. (1)) and parameter identification.

    python scripts/sensitivity.py            # full sweep into out/sensitivity/ (sensitivity.json, figures/)
    python scripts/sensitivity.py --quick    # 3 stiffnesses x 2 speeds, one identification seed
    python scripts/sensitivity.py --json docs/sensitivity.json --fig-dir docs/figures --overwrite   # the docs

See docs/SENSITIVITY.md for the method and the results, hopnewton/tools/sensitivity/ for the options.
"""

import os
import sys
from pathlib import Path

# Before Warp is imported (hopnewton.tools.sensitivity imports it): the repository's kernel cache.
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".cache" / "warp"))

from hopnewton.tools.sensitivity import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
