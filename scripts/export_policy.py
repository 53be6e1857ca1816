"""Export a checkpoint as TorchScript + ONNX (observation -> throttle).

``python scripts/export_policy.py RUN/model_N.pt [OUT_DIR] [--overwrite]`` (the run dir must hold config.json;
OUT_DIR defaults to ``exported_<stem>/`` beside the checkpoint). See hopnewton/apps/export_policy.py.
"""

import sys

from hopnewton.apps.export_policy import main

if __name__ == "__main__":
    sys.exit(main())
