"""Train a hopping policy: ``python scripts/train.py --task hop_forward [key=value ...]``."""

import sys

from hopnewton.apps.train import main

if __name__ == "__main__":
    sys.exit(main())
