"""``python -m shiprl.onnx_export RUN_DIR``: export a run's policy as ONNX.

The command line only; the code is :mod:`shiprl.evaluation.onnx_export`.
"""

import sys

from shiprl.evaluation.onnx_export import main

if __name__ == "__main__":
    sys.exit(main())
