"""``python -m shiprl.evaluate policy=... [key=value ...]``: evaluate a controller on start states.

The command line only; the code is :mod:`shiprl.evaluation.evaluate`.
"""

from shiprl.evaluation.evaluate import main

if __name__ == "__main__":
    main()
