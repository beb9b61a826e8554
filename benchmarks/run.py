"""Run the benchmarks: `python benchmarks/run.py [--quick] [--json out.json] [--markdown]`.

The same as `pvpdw bench` (the logic is in pvpdw_cosim.bench, the options in
pvpdw_cosim.cli.bench).
"""
import sys

from pvpdw_cosim.cli import main

if __name__ == "__main__":   # the guard matters: the sweep rows start worker processes (spawn)
    sys.exit(main(["bench", *sys.argv[1:]]))
