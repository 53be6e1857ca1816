"""Evaluate a policy or baseline: ``python scripts/evaluate.py --checkpoint RUN/model_300.pt --vx 1.5 --z 0.4``.

See ``python scripts/evaluate.py --help`` and docs/EVALUATION.md.
"""

import sys

from hopnewton.apps.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
