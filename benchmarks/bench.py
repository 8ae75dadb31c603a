"""Run the benchmarks of `plir bench` from a checkout: python benchmarks/bench.py [--json]."""

import json
import sys

from plir_twin.apps.bench import format_report, run

if __name__ == "__main__":
    result = run()
    print(json.dumps(result, indent=2) if "--json" in sys.argv else format_report(result))
