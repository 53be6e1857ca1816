"""Export a checkpoint as TorchScript + ONNX (observation -> throttle).

``python scripts/export_policy.py RUN/model_N.pt [OUT_DIR]`` (the run dir must hold config.json).
"""

import sys
from pathlib import Path

from hopnewton.cli import run_cli
from hopnewton.model import AssetError
from hopnewton.train import TrainError, export_checkpoint


def main() -> int:
    if len(sys.argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(sys.argv[2]) if len(sys.argv) == 3 else None

    def body():
        paths = export_checkpoint(Path(sys.argv[1]), out)
        print(f"wrote {paths['jit']} and {paths['onnx']}")

    return run_cli(body, (TrainError, AssetError))


if __name__ == "__main__":
    sys.exit(main())
