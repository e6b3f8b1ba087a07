"""``python -m shiprl.report <multirun folder>``: the results table of a sweep.

The command line only; the code is :mod:`shiprl.analysis.report`.
"""

import sys

from shiprl.analysis.report import main

if __name__ == "__main__":
    sys.exit(main())
