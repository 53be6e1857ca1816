"""Play a policy live in Newton's viewer and steer it, or record it:
``python scripts/play.py --checkpoint models/hop_forward/model_1199.pt [--record out/hop.mp4]``.

See ``python scripts/play.py --help`` and docs/EVALUATION.md.
"""

import sys

from hopnewton.apps.play import main

if __name__ == "__main__":
    sys.exit(main())
