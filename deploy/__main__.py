"""`python -m dsa ...` is `dsa ...` (the launcher starts agent processes as `python -m dsa agent`)."""

import sys

from dsa.cli import main

sys.exit(main())
