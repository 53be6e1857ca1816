"""Train candidate recipes side by side, evaluate each, rank them: ``python scripts/sweep.py SPEC.toml --out DIR``."""

import sys

from hopnewton.tools.sweep import main

if __name__ == "__main__":
    sys.exit(main())
