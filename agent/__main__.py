"""`python -m agent --id N`: one robot's firmware over Zenoh (see agent/node.py)."""

import argparse
import sys

from agent.node import add_arguments, run_from_args

if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m agent", description="Run robot firmware over Zenoh.")
    add_arguments(ap)
    sys.exit(run_from_args(ap.parse_args()))
