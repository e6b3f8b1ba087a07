"""``python -m shiprl.selection RUN [RUN ...]``: what model selection gains, judged on
held-out starts, from the validated policies a run kept (``eval.save_policies=true``).

The command line only; the code is :mod:`shiprl.analysis.selection`.
"""

import sys

from shiprl.analysis.selection import main

if __name__ == "__main__":
    sys.exit(main())
