"""python -m pvpdw_cosim.periodic {periodic,continue} ..."""
import sys

from .commands import main

sys.exit(main())
