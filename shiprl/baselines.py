"""``python -m shiprl.baselines``: the pursuit's gain grid on the validation starts.

The command line only; the code is :mod:`shiprl.evaluation.baselines`.
"""

from shiprl.evaluation.baselines import main

if __name__ == "__main__":
    main()
