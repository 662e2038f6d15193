"""`dsa`: the command line of the DSA swarm emulator.

Each subcommand lives in its own module of deploy/ and exposes ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Heavy imports happen inside ``run`` so
``dsa --help`` stays fast. Conventions: results on stdout (a summary table, or exactly one
JSON object with --json), progress and logs on stderr; exit 0 on success, non-zero with a
one-line reason otherwise.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from dsa.cli.helpformat import HelpFormatter
from dsa.protocol.errors import PluginError, SettingsError, exit_code_of

# name -> module; the order is the order of `dsa --help`.
COMMANDS: dict[str, str] = {
    "run": "dsa.cli.run",
    "sim": "dsa.cli.sim",
    "world": "dsa.cli.world",
    "agent": "dsa.cli.agent",
    "router": "dsa.cli.router",
    "bench": "dsa.cli.bench",
    "experiment": "dsa.cli.experiment",
    "dots": "dsa.cli.dots",
    "certs": "dsa.cli.certs",
    "plugins": "dsa.cli.plugins",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole `dsa` parser, or with `only` one subcommand's: an agent process or a robot's
    shell (`python -m dsa agent`, `dsa dots robot`) imports its own subcommand and nothing of
    the emulator's (the robot's slim install has no pymunk or rerun)."""
    parser = argparse.ArgumentParser(
        prog="dsa",
        description=(
            "Distributed Spatial Awareness swarm emulator. Start with `dsa run` (10 robot "
            "processes over Zenoh, converging on a shared reference frame) or `dsa sim` "
            "(the same firmware in one process, for fast sweeps)."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        if only is not None and name != only:
            continue
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue  # subcommand not built yet
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           formatter_class=HelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def compiled_firmware_modules(package_dir: Path) -> list[str]:
    """The modules of `package_dir` that run from a compiled extension (tools/native.py builds
    the firmware core in place to measure it); mypyc's own group library is not one."""
    return sorted(p.name.split(".")[0] for p in package_dir.glob("*.so") if not p.name.startswith("_"))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    import dsa.agent as agent

    compiled = compiled_firmware_modules(Path(agent.__file__).parent)
    if compiled:  # results are the same bits, but a build older than its sources runs the old code
        print(f"dsa: the firmware core runs compiled ({', '.join(compiled)}): `python tools/native.py status` "
              "says whether a source changed since the build, `clean` removes it", file=sys.stderr)
    try:
        return int(args._run(args) or 0)
    except SettingsError as exc:
        print(f"dsa {args.command}: {exc}", file=sys.stderr)
        return 2
    except PluginError as exc:  # a plugin that failed before the run (a run's own: deploy/cli/finish.py)
        print(f"dsa {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f"dsa {args.command}: interrupted", file=sys.stderr)
        return exit_code_of(exc)

