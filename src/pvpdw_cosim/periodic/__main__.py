"""Moved: `python -m pvpdw_cosim.periodic` is now `pvpdw periodic / pvpdw continue`. This module only says so."""
import sys

if __name__ == "__main__":
    print("pvpdw: error: `python -m pvpdw_cosim."
          "periodic` is now `pvpdw periodic / pvpdw continue` (see pvpdw --help)", file=sys.stderr)
    sys.exit(2)
