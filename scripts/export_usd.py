"""Write a time-sampled USD stage of a rollout: ``python scripts/export_usd.py --policy hover --out out/hover.usda``.

See ``python scripts/export_usd.py --help`` and docs/EVALUATION.md.
"""

import sys

from hopnewton.apps.export_usd import main

if __name__ == "__main__":
    sys.exit(main())
