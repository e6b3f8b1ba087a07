"""``python -m shiprl.bench [--section ...]``: the throughput benchmarks.

The command line only; the code is :mod:`shiprl.analysis.bench`.
"""

from shiprl.analysis.bench import main

if __name__ == "__main__":
    main()
