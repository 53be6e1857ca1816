"""Reproduce the results section: ``python scripts/reproduce.py [--update-repo]`` (``--quick``: a CPU smoke run).

Trains every task side by side with its defaults, evaluates each and writes RESULTS.md; see
hopnewton/tools/reproduce/run.py.
"""

import sys

from hopnewton.tools.reproduce.run import main

if __name__ == "__main__":
    sys.exit(main())
