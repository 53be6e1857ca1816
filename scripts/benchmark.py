"""Throughput benchmark: ``python scripts/benchmark.py [--device cuda:0] [--sweep-options] [--profile]``.

Writes benchmark.json, benchmark.md and throughput.png to docs/benchmarks/<device-name>/ (see
hopnewton/benchmark.py for what each row measures).
"""

import sys

from hopnewton.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
