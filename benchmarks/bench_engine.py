"""Engine vs NumPy reference, side by side in one run. Usage: python benchmarks/bench_engine.py [--quick]

Prints the same JSON object as `myometrium bench --json`.
"""

import json
import sys

from myometrium.bench import run_benchmarks

if __name__ == "__main__":
    print(json.dumps(run_benchmarks(quick="--quick" in sys.argv), indent=2))
