"""Fuzz the env: ``python scripts/fuzz.py [--device cuda:0] [--num-envs 4096] [--steps 2000]``.

Random, extreme and non-finite actions, extreme commands, NaN states and widened domain randomization; reports
resets by cause and non-finite values caught, and exits 1 if anything non-finite leaked (hopnewton/tools/fuzz.py).
"""

import sys

from hopnewton.tools.fuzz import main

if __name__ == "__main__":
    sys.exit(main())
