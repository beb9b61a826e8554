"""Run the benchmarks: `python benchmarks/run.py [--quick] [--json out.json] [--markdown]`.

A thin wrapper; the logic is in pvpdw_cosim.bench (also `pvpdw bench`).
"""
import sys

from pvpdw_cosim.bench import main

if __name__ == "__main__":   # the guard matters: the sweep rows start worker processes (spawn)
    sys.exit(main())
