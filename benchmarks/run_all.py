"""Run every benchmark in turn (`make bench`); each prints its own ratios against a baseline
measured in the same run. Pass names to run a subset: `python -m benchmarks.run_all log replay`."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def main() -> int:
    here = Path(__file__).parent
    names = sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    wanted = sys.argv[1:] or names
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(names)}", file=sys.stderr)
        return 2
    for name in wanted:
        print(f"\n=== benchmarks.bench_{name} ===", flush=True)
        start = time.perf_counter()
        module = importlib.import_module(f"benchmarks.bench_{name}")
        saved = sys.argv
        sys.argv = [f"bench_{name}"]
        try:
            module.main()
        finally:
            sys.argv = saved
        print(f"=== {name}: {time.perf_counter() - start:.1f} s ===", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
