"""`dsa plugins`: every registered plugin, its kind, distribution and version (protocol/plugins.py)."""

from __future__ import annotations

import argparse

HELP = "list the plugins: behaviours, scenarios, shapes, radio models, adversaries and metrics"
DESCRIPTION = (
    "Lists every plugin registered through the entry-point groups dsa.behaviours, dsa.scenarios, "
    "dsa.shapes, dsa.radio_models, dsa.adversaries and dsa.metrics: name, kind, distribution and "
    "version (the built-ins come from dsa-swarm). Nothing is imported but the metadata. How to "
    "write and register one: docs/plugins.md."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from dsa.protocol.plugins import GROUPS

    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--kind", choices=tuple(GROUPS), help="only the plugins of this kind")


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from dsa.protocol.plugins import GROUPS, all_plugins

    found = [p for p in all_plugins() if args.kind is None or p.kind == args.kind]
    if args.json:
        print(json.dumps({"plugins": [p.as_dict() for p in found],
                          "groups": {k: g for k, g in GROUPS.items() if args.kind in (None, k)}}, indent=1))
        return 0
    rows = [("name", "kind", "distribution", "version"), *((p.name, p.kind, p.distribution, p.version) for p in found)]
    widths = [max(len(r[j]) for r in rows) for j in range(4)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    clashes = sorted({(p.kind, p.name) for p in found if sum(q.kind == p.kind and q.name == p.name for q in found) > 1})
    for kind, name in clashes:
        print(f"dsa plugins: {kind.replace('_', ' ')} '{name}' is registered twice: uninstall one of them",
              file=sys.stderr)
    return 0
