"""Step benchmark (see warpdem/bench.py): python tools/bench_step.py --dim 2 3 --n 1000 10000 100000"""

import sys

from warpdem.bench import main

if __name__ == "__main__":
    sys.exit(main())
