"""``python -m shiprl.tuning <folder>``: the tuning table of a hyperparameter sweep.

The command line only; the code is :mod:`shiprl.analysis.tuning`.
"""

import sys

from shiprl.analysis.tuning import main

if __name__ == "__main__":
    sys.exit(main())
