"""`python -m world`: the world process over Zenoh (see world/server.py)."""

import sys

from world.server import main

if __name__ == "__main__":
    sys.exit(main())
