"""`python -m dsa ...` is `dsa ...` (tests and benchmarks start the CLI this way)."""

import sys

from dsa.cli import main

sys.exit(main())
