"""Throughput benchmark: ``python scripts/benchmark.py [--device cuda:0] [--sweep-options] [--profile]``.

Writes benchmark.json, benchmark.md and throughput.png to out/benchmarks/<device-name>/, or to ``--out DIR``
(the committed results: ``--out docs/benchmarks/<device-name> --overwrite``); see hopnewton/tools/benchmark/ for what
each row measures and docs/PERFORMANCE.md for the results.
"""

import sys

from hopnewton.tools.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
