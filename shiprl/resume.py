"""``python -m shiprl.resume RUN_DIR [key=value ...]``: continue a run from its checkpoint.

The command line only; the code is :mod:`shiprl.training.resume`.
"""

from shiprl.training.resume import main

if __name__ == "__main__":
    main()
