"""Moved: `python -m pvpdw_cosim.export.fuzz` is now `pvpdw fuzz`. This module only says so."""
import sys

if __name__ == "__main__":
    print("pvpdw: error: `python -m pvpdw_cosim."
          "export.fuzz` is now `pvpdw fuzz` (see pvpdw --help)", file=sys.stderr)
    sys.exit(2)
