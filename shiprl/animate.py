"""``python -m shiprl.animate RUN_DIR``: a GIF or MP4 of a run's greedy episodes.

The command line only; the code is :mod:`shiprl.analysis.animate`.
"""

import sys

from shiprl.analysis.animate import main

if __name__ == "__main__":
    sys.exit(main())
