"""`python -m pvpdw_cosim.cli`: the same as the `pvpdw` command."""
import sys

from pvpdw_cosim.cli import main

sys.exit(main())
