"""``python -m shiprl.reachability [POLICY ...]``: how many random starts can be steered
through the gate at all, and where given policies lose starts that can be.

The command line only; the code is :mod:`shiprl.analysis.reachability`.
"""

import sys

from shiprl.analysis.reachability import main

if __name__ == "__main__":
    sys.exit(main())
