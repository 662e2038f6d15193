"""Are this tree's results bit-identical to another revision's? Nine scenarios, byte for byte.

Why: speed work on the firmware, the world or the frames must not move a single result, or
every cached sweep (runs/cache) and every figure in docs/results.md goes stale. This runs the
same nine `dsa sim` scenarios in this tree and in a reference revision (exported with
`git archive`, run with this interpreter) and compares, byte for byte, each run's
`--export-graph` file (every robot's final factor graph: beliefs, messages, ops), its
timeseries.csv and robots.csv, and its summary and metrics.json with the wall-clock keys
(wall_s, rtf, cpu_s, rtf_cpu) and the provenance keys (config, config_exact, provenance:
the run's settings by name, the version, the plugins and the source fingerprint,
deploy/config.py rule 3) taken out: those describe a run, they do not decide its result, and
the provenance differs between any two revisions by construction. Exit 0 when all nine agree,
1 otherwise. The sweep cache's canary (deploy/experiments/canary.py) is a few-seconds sample
of these nine; this is the exhaustive check.

    python tools/same_results.py                  # against main
    python tools/same_results.py --ref 597ffa5    # against a commit
    python tools/same_results.py --keep DIR       # keep both trees' outputs in DIR

The reference's outputs are cached under runs/same-results/<commit>/ (a commit's results
never change); this tree's are made afresh every time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SCENARIOS: dict[str, list[str]] = {
    "convergence": ["--duration", "120"],
    "convergence-eager": ["--duration", "90", "--eager", "--seed", "2"],
    "convergence-dwell-belief": ["--duration", "90", "--comms-dwell", "1", "--reanchor", "belief", "--seed", "3"],
    "convergence-push-slow": ["--duration", "90", "--rw-collision", "push", "--t-message", "0.5", "--seed", "4"],
    "shapes": ["--scenario", "shapes", "--robots", "30", "--arena", "3", "--duration", "60",
               "--shape-interval", "15", "--seed", "5"],
    "logistics-ke": ["--scenario", "logistics", "--carriers", "5", "--v-agg", "0.01", "--duration", "120",
                     "--seed", "6"],
    "logistics-rw": ["--scenario", "logistics", "--behaviour", "rw", "--carriers", "3", "--duration", "90",
                     "--seed", "7"],
    "swarm-300": ["--robots", "300", "--arena", "27.39", "--duration", "20", "--seed", "8"],
    "logistics-200": ["--scenario", "logistics", "--robots", "200", "--arena", "22.36", "--carriers",
                      "20", "--v-agg", "0.01", "--duration", "15", "--seed", "9"],
}
"""Name -> `dsa sim` arguments: every behaviour, both re-anchorings and collision rules, eager
and dwell exchanges, carriers moving and static, a swarm of 30; and two swarms large enough
(300 and 200 robots at the paper's density) that sensing and radio gating take the
spatial-index path (world/neighbours.py) rather than the dense one."""

WALL_CLOCK = ("wall_s", "rtf", "cpu_s", "rtf_cpu")
PROVENANCE = ("config", "config_exact", "provenance")
"""Keys that describe a run rather than decide it (deploy/config.PROVENANCE_KEYS), left out like WALL_CLOCK."""
DESCRIPTIVE = WALL_CLOCK + PROVENANCE
FILES = ("graph.json", "timeseries.csv", "robots.csv")


def _run(tree: Path, name: str, out: Path) -> None:
    """One scenario in `tree`, outputs in `out` (summary.json plus the files of FILES)."""
    out.mkdir(parents=True, exist_ok=True)
    path, entry = _layout(tree)
    cmd = [sys.executable, "-c", f"import sys; from {entry} import main; sys.exit(main(sys.argv[1:]))",
           "sim", *SCENARIOS[name], "--json", "--out", str(out / "run"), "--export-graph", str(out / "graph.json"),
           "--viewer", "none", "--no-rrd", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(path), "PYTHONHASHSEED": "0"}
    p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
    if p.returncode:
        raise SystemExit(f"{name} failed in {tree} (exit {p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    (out / "summary.json").write_text(_decisive(p.stdout))
    (out / "metrics.json").write_text(_decisive((out / "run" / "metrics.json").read_text()))
    for f in ("timeseries.csv", "robots.csv"):
        shutil.move(out / "run" / f, out / f)
    shutil.rmtree(out / "run")


def _decisive(text: str) -> str:
    """A result object's JSON without the keys of DESCRIPTIVE, canonical (sorted keys)."""
    obj = json.loads(text)
    for k in DESCRIPTIVE:
        obj.pop(k, None)
    return json.dumps(obj, sort_keys=True, indent=1)


def _same(a: Path, b: Path) -> bool:
    """Byte for byte; a summary or metrics.json as _decisive has it (a reference cached before the
    provenance keys were dropped compares the same)."""
    if a.suffix == ".json" and a.name != "graph.json":
        return _decisive(a.read_text()) == _decisive(b.read_text())
    return a.read_bytes() == b.read_bytes()


def _layout(tree: Path) -> tuple[Path, str]:
    """(the PYTHONPATH entry, the CLI's module) that run `tree`'s own code.

    This checkout runs as installed (`pip install -e .`: the `dsa` namespace). A revision from
    before the one namespace (docs/decisions.md#d89) imports its folders by their bare
    names from the tree itself. A reference revision that has the namespace is laid out as the
    wheel would be (deploy/ as dsa/, the three cores inside it) in the exported copy, so that it
    does not import this checkout's installed code instead of its own.
    """
    if tree == ROOT:
        return ROOT, "dsa.cli"
    if '"dsa" = "deploy"' not in (tree / "pyproject.toml").read_text():
        return tree, "deploy.cli"
    ns = tree / "_namespace"
    if not ns.exists():
        shutil.copytree(tree / "deploy", ns / "dsa")
        for core in ("agent", "world", "protocol"):
            shutil.copytree(tree / core, ns / "dsa" / core)
    return ns, "dsa.cli"


def _export(rev: str, dest: Path) -> str:
    """`git archive` of `rev` into `dest`; returns the full commit id."""
    sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, capture_output=True,
                         text=True, check=False)
    if sha.returncode:
        raise SystemExit(f"unknown revision {rev!r}: give a branch or commit of this repository")
    commit = sha.stdout.strip()
    with tempfile.TemporaryFile() as tf:
        subprocess.run(["git", "archive", "--format=tar", commit], cwd=ROOT, stdout=tf, check=True)
        tf.seek(0)
        with tarfile.open(fileobj=tf) as tar:
            tar.extractall(dest, filter="data")
    return commit


def _reference(rev: str, cache: Path) -> Path:
    """The reference revision's outputs, made once per commit."""
    with tempfile.TemporaryDirectory() as tmp:
        commit = _export(rev, Path(tmp))
        done = cache / commit
        if all((done / name / "summary.json").is_file() for name in SCENARIOS):
            return done
        part = cache / f"{commit}.part"
        shutil.rmtree(part, ignore_errors=True)
        for name in SCENARIOS:
            print(f"reference {commit[:10]}: {name}", file=sys.stderr)
            _run(Path(tmp), name, part / name)
        shutil.rmtree(done, ignore_errors=True)
        part.rename(done)  # complete or absent, never half-written
        return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="main", help="revision to compare against (default: main)")
    ap.add_argument("--cache", default=str(ROOT / "runs" / "same-results"), help="where reference outputs are kept")
    ap.add_argument("--keep", metavar="DIR", help="also copy both trees' outputs to DIR/ref and DIR/this")
    a = ap.parse_args(argv)
    ref = _reference(a.ref, Path(a.cache))
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        this = Path(tmp)
        for name in SCENARIOS:
            print(f"this tree: {name}", file=sys.stderr)
            _run(ROOT, name, this / name)
            diff = [f for f in ("summary.json", "metrics.json", *FILES) if not _same(this / name / f, ref / name / f)]
            bad += bool(diff)
            print(f"{name:26s} {'identical' if not diff else 'DIFFERS: ' + ', '.join(diff)}")
        if a.keep:
            shutil.copytree(ref, Path(a.keep) / "ref", dirs_exist_ok=True)
            shutil.copytree(this, Path(a.keep) / "this", dirs_exist_ok=True)
    print(f"{len(SCENARIOS) - bad} of {len(SCENARIOS)} scenarios bit-identical to {a.ref} ({ref.name[:10]})")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
