"""Instructions per tick of the in-process runner, counted by valgrind: a load-free speed figure.

Why: this machine is shared, and the wall-clock speed of the same code varies by 1.5x from
one minute to the next, so a 5 % change cannot be seen in `dsa sim --json`. The number of
machine instructions a tick executes does not depend on the load. It is counted with
callgrind for a short and a long run of the same scenario, so that the difference is the
ticks alone, without start-up and imports (about 30 s under valgrind each).

    python bench/instructions.py                    # 10 robots, 5 m arena, 600 ticks
    python bench/instructions.py --robots 40 --arena 10 --ticks 300

PYTHONHASHSEED is fixed at 0 and OPENBLAS_NUM_THREADS at 1 (unless set): salted string
hashes and OpenBLAS's spinning worker threads each moved the count of the same code by a
few per cent from run to run. Needs valgrind (apt-get install valgrind).
Instructions are not time (cache misses and branches differ), so quote the wall-clock
figures as well; use this one to compare two versions of the code.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
_RUN = """
from bench.inprocess_split import split
split({robots}, {arena}, {ticks} / 60.0, {seed})
"""


def _interpreter() -> str:
    """This interpreter's binary, as valgrind must start it to count the interpreter itself.

    A venv's `python` is a symlink to the binary and must be started by that name (resolving
    it would leave the venv and its packages behind); a pyenv shim is a shell script, which
    valgrind would count instead, so a script is resolved to the binary it stands for.
    """
    with open(sys.executable, "rb") as f:
        return os.path.realpath(sys.executable) if f.read(2) == b"#!" else sys.executable


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(_ROOT), os.environ.get("PYTHONPATH")]))}


def warm_kernels() -> None:
    """Compile the firmware's kernels under valgrind once, uncounted. numba keys its cache by
    the CPU it sees, and valgrind's emulated CPU is another one: without this each counted run
    would compile them afresh, and compiling dwarfs the ticks (a difference of -56 M
    instructions per tick was what came out)."""
    code = "from dsa.agent import graph_arrays; graph_arrays.warm()"
    subprocess.run(["valgrind", "--tool=none", _interpreter(), "-c", code], capture_output=True, env=_env(),
                   cwd=_ROOT, check=False)


def instructions(robots: int, arena: float, ticks: int, seed: int) -> int:
    """Instructions callgrind counts for a whole process that runs `ticks` ticks."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", _interpreter(),
               "-c", _RUN.format(robots=robots, arena=arena, ticks=ticks, seed=seed)]
        env = _env()
        # String hashes are salted per process, and the salt moves dict probing by a few per
        # cent of the instructions: a fixed salt makes two runs of the same code count alike.
        env.setdefault("PYTHONHASHSEED", "0")
        # OpenBLAS's idle worker threads spin for a while, and callgrind counts every thread:
        # with them the count moved by 5 % between runs of the same tree.
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=_ROOT, check=False)
        m = re.search(r"Collected : (\d+)", p.stderr)
        if p.returncode or not m:
            raise SystemExit(f"valgrind failed (exit {p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
        return int(m.group(1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--arena", type=float, default=5.0)
    ap.add_argument("--ticks", type=int, default=600, help="ticks counted (the long run has this many more)")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("valgrind is not installed: apt-get install valgrind", file=sys.stderr)
        return 1
    warm_kernels()
    warm = 60  # the short run: start-up, imports and the first second of the swarm
    short = instructions(a.robots, a.arena, warm, a.seed)
    long = instructions(a.robots, a.arena, warm + a.ticks, a.seed)
    per_tick = (long - short) / a.ticks
    print(f"in-process, {a.robots} robots, {a.arena:g} m arena, ticks {warm}-{warm + a.ticks}: "
          f"{per_tick / 1e6:.3f} M instructions per tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
