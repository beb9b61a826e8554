"""Moved: `python -m pvpdw_cosim.export.memcheck` is now `pvpdw memcheck`. This module only says so."""
import sys

if __name__ == "__main__":
    print("pvpdw: error: `python -m pvpdw_cosim."
          "export.memcheck` is now `pvpdw memcheck` (see pvpdw --help)", file=sys.stderr)
    sys.exit(2)
