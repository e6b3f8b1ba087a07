"""``python -m shiprl.plots <run or multirun folder>``: a run's or a sweep's figures.

The command line only; the code is :mod:`shiprl.analysis.plots`.
"""

import sys

from shiprl.analysis.plots import main

if __name__ == "__main__":
    sys.exit(main())
