"""Pack the sweep cache's current runs into docs/results/runs-cache-v<CACHE_VERSION>.tar.xz, or re-key an archive.

Why: a fresh checkout has no runs/cache (it is git-ignored), and the paper's figures take
CPU-hours; the archive lets `dsa experiment NAME --seeds 50` resume where the last sweep
stopped, and `dsa experiment NAME --preset full --cached-only` redraw a figure without
running anything. Only runs whose file name is still their spec's key are packed (a run cached
by other code, or before a behaviour revision, deploy/experiments/sweep.BEHAVIOUR_REVISIONS,
is stale and left out), and the 150-robot shape runs are left out by default (10 MB each;
their figure needs only 3 seeds).

    python tools/pack_cache.py                 # runs/cache -> docs/results/runs-cache-v4.tar.xz
    mkdir -p runs/cache && tar xJf docs/results/runs-cache-v4.tar.xz -C runs/cache   # restore
    python tools/pack_cache.py --rekey docs/results/runs-cache-v4.tar.xz   # in place, after a change that moved no result
    python tools/pack_cache.py --rekey OLD-v3.tar.xz   # an archive of older keys -> docs/results/runs-cache-v4.tar.xz

Every archive holds, beside its runs, MANIFEST (`cache-key.txt`, not a run: its name does not
end in .json): the key function that named them (CACHE_VERSION, BEHAVIOUR_REVISIONS, the
canary digest, deploy/experiments/canary.py), how many runs there are, and the archives
it was re-keyed from, oldest first.

--rekey ARCHIVE renames every run of an archive made by other code to today's key
(sweep.spec_key: its stored spec, today's CACHE_VERSION, revisions and canary digest) and
writes the archive --out (the same file re-keys it in place: it is read whole first and
replaced whole); the runs' bytes are not touched. It first checks each name
against the key function that wrote it (the archive's MANIFEST; an archive without one is
CACHE_VERSION N of its file name runs-cache-vN, keyed without a canary, as up to 3): a
run whose name is not its spec's key under that function, or whose behaviour's revision
is not today's, is stale and left out.

Re-keying is sound only when the code that made the archive gives results bit-identical to
today's: `python tools/same_results.py --ref COMMIT` against that code must say 9 of 9
identical first. As a check of its own, --rekey then runs again, with today's code, the
cheapest archived run of each kind of spec (its keys, scenario and behaviour; --verify N of
them, every scenario and behaviour among them first), and writes nothing if any figure of
today's result differs from the archived one (a figure the archived result lacks, added
since, is not compared, at any depth). runs-cache-v4.tar.xz is runs-cache-v3.tar.xz (4094
runs of CACHE_VERSION 3) re-keyed so: the code that made v3 gives the results of 710adfb,
and today's code is bit-identical to 710adfb (same_results --ref 710adfb: 9 of 9), and the
12 runs re-run by --verify gave their archived figures.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import sys
import tarfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.experiments.canary import canary_digest
from dsa.experiments.sweep import BEHAVIOUR_REVISIONS, CACHE_VERSION, _behaviour_of, key_of, spec_key

MANIFEST = "cache-key.txt"
"""The archive member that says which key function named its runs (not a run: no .json)."""
SHAPES_NOTE = "the shapes runs (150 robots, 10 MB each) are left out unless --with-shapes"


def manifest(runs: int, **extra: Any) -> dict[str, Any]:
    """Today's key function, as MANIFEST records it."""
    return {"cache_version": CACHE_VERSION, "behaviour_revisions": dict(BEHAVIOUR_REVISIONS),
            "canary": canary_digest(), "runs": runs, **extra}


def write_archive(out: Path, members: list[tuple[str, bytes, float]], meta: dict[str, Any]) -> None:
    """(name, bytes, mtime) members, sorted by name, and MANIFEST, into ``out`` (xz, preset 9), whole or not at all."""
    tmp = out.with_name(out.name + ".tmp")  # written whole, then renamed: an interrupted pack loses no archive
    with tarfile.open(tmp, "w:xz", preset=9) as tar:
        for name, data, mtime in [(MANIFEST, (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode(), 0.0),
                                  *sorted(members)]:
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode = len(data), int(mtime), 0o644
            tar.addfile(info, io.BytesIO(data))
    os.replace(tmp, out)


def pack(cache: Path, out: Path, with_shapes: bool) -> int:
    members, stale, skipped = [], 0, 0
    for f in sorted(cache.glob("*.json")):
        try:
            data = f.read_bytes()
            rec = json.loads(data)
        except (OSError, ValueError):
            stale += 1
            continue
        spec = rec.get("spec") or {}
        if spec_key(spec) != f.stem:
            stale += 1
            continue
        if spec.get("scenario") == "shapes" and not with_shapes:
            skipped += 1
            continue
        members.append((f.name, data, f.stat().st_mtime))
    write_archive(out, members, manifest(len(members)))
    print(f"{len(members)} runs -> {out} ({out.stat().st_size / 1e6:.1f} MB); {stale} stale or unreadable and "
          f"{skipped} shapes runs left out")
    return 0


def archive_key_function(tar: tarfile.TarFile, path: Path, version: int | None) -> dict[str, Any]:
    """The key function that named an archive's runs: its MANIFEST, else CACHE_VERSION N of its name."""
    try:
        fh = tar.extractfile(MANIFEST)
    except KeyError:
        fh = None
    if fh is not None:
        m = json.loads(fh.read())
        return {"version": int(m["cache_version"]), "digest": m.get("canary"),
                "revisions": dict(m.get("behaviour_revisions", BEHAVIOUR_REVISIONS)),
                "history": list(m.get("rekeyed_from", []))}
    if version is None:
        found = re.search(r"-v(\d+)\.tar", path.name)
        if not found:
            raise SystemExit(f"{path}: no {MANIFEST} and no -vN in its name: say which CACHE_VERSION made it (--from-version)")
        version = int(found.group(1))
    if version > 3:
        raise SystemExit(f"{path}: a CACHE_VERSION {version} archive without {MANIFEST}: its canary digest is unknown")
    return {"version": version, "digest": None, "revisions": dict(BEHAVIOUR_REVISIONS), "history": []}  # <= 3: no canary


_ABSENT = object()


def _differs(ours: Any, theirs: Any, where: str) -> list[str]:
    """Where today's value differs from the archived one; a key the archived dict lacks (added since) is not compared."""
    if isinstance(theirs, dict) and isinstance(ours, dict):
        return [d for k in sorted(theirs) for d in _differs(ours.get(k, _ABSENT), theirs[k], f"{where}.{k}")]
    return [] if ours == theirs else [where]


def verify(records: list[dict[str, Any]], n: int) -> None:
    """Run again the cheapest record of each kind of spec, n of them, and stop unless today's figures are the archived ones."""
    from dsa.experiments.canary import WALL_CLOCK
    from dsa.experiments.sweep import run_one, spec_cost

    kinds: dict[tuple, dict[str, Any]] = {}
    for rec in sorted(records, key=lambda r: (float(r["result"].get("simulated_s") or 0.0) * float(r["spec"].get("robots", 10)),
                                              json.dumps(r["spec"], sort_keys=True))):
        if "skipped" in rec["result"]:
            continue
        spec = rec["spec"]
        kinds.setdefault((tuple(sorted(k for k in spec if k != "seed")), spec.get("scenario"), _behaviour_of(spec)), rec)
    # the cheapest of each scenario and behaviour first, then the cheapest of the other kinds
    firsts: dict[tuple, dict[str, Any]] = {}
    for kind, rec in kinds.items():
        firsts.setdefault(kind[1:], rec)
    picked = [*firsts.values(), *(r for r in kinds.values() if all(r is not f for f in firsts.values()))][:n]
    for i, rec in enumerate(picked, 1):
        ours = run_one(rec["spec"])
        theirs = rec["result"]
        differ = [d for k in sorted(theirs) if k not in WALL_CLOCK for d in _differs(ours.get(k, _ABSENT), theirs[k], k)]
        cost = spec_cost(rec["spec"])
        print(f"verify {i}/{len(picked)}: {json.dumps(rec['spec'], sort_keys=True)} (cost {cost:g}): "
              f"{'same' if not differ else 'DIFFERS: ' + ', '.join(differ)}", file=sys.stderr)
        if differ:
            raise SystemExit("today's code does not give the archived results: re-keying would serve stale runs; "
                             "nothing written")


def rekey(src: Path, out: Path, version: int | None, with_shapes: bool, n_verify: int = 0) -> int:
    """Rename an archive's runs to today's keys (the module's docstring says when that is sound)."""
    members, stale, skipped, unchanged = [], 0, 0, 0
    with tarfile.open(src, "r:xz") as tar:
        old = archive_key_function(tar, src, version)
        for info in tar:
            name = Path(info.name).name
            if not info.isfile() or name == MANIFEST or not name.endswith(".json"):
                continue
            fh = tar.extractfile(info)
            assert fh is not None  # a regular file
            data = fh.read()
            try:
                spec = json.loads(data).get("spec") or {}
            except ValueError:
                stale += 1
                continue
            behaviour = _behaviour_of(spec)
            if key_of(spec, old["digest"], old["version"], old["revisions"]) != name[:-len(".json")] \
                    or old["revisions"].get(behaviour, 1) != BEHAVIOUR_REVISIONS.get(behaviour, 1):
                stale += 1
                continue
            if spec.get("scenario") == "shapes" and not with_shapes:
                skipped += 1
                continue
            new = f"{spec_key(spec)}.json"
            unchanged += new == name
            members.append((new, data, info.mtime))
    if len({m[0] for m in members}) != len(members):
        raise SystemExit(f"{src}: two runs of the same spec: not a cache archive")
    if n_verify:
        verify([r for r in (json.loads(m[1]) for m in members) if "result" in r], n_verify)
    hop = {"archive": src.name, "cache_version": old["version"], "canary": old["digest"], "runs": len(members)}
    write_archive(out, members, manifest(len(members), rekeyed_from=[*old["history"], hop]))
    print(f"{len(members)} runs of {src} (CACHE_VERSION {old['version']}) re-keyed to CACHE_VERSION {CACHE_VERSION}, "
          f"canary {canary_digest()} -> {out} ({out.stat().st_size / 1e6:.1f} MB); {stale} stale or unreadable and "
          f"{skipped} shapes runs left out, {unchanged} kept their name")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", default=str(ROOT / "runs" / "cache"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / f"runs-cache-v{CACHE_VERSION}.tar.xz"))
    ap.add_argument("--with-shapes", action="store_true", help=f"also pack the shapes runs ({SHAPES_NOTE})")
    ap.add_argument("--rekey", metavar="ARCHIVE",
                    help="rename an archive's runs to today's keys and write --out (only for an archive made by code "
                    "whose results are bit-identical to today's: tools/same_results.py)")
    ap.add_argument("--verify", type=int, default=12, metavar="N",
                    help="--rekey: first run again N archived runs, one of each kind of spec, and stop if a result "
                    "differs (default: 12; 0: none)")
    ap.add_argument("--from-version", type=int, default=None,
                    help="--rekey: the CACHE_VERSION of an archive without a manifest (default: its name's -vN)")
    a = ap.parse_args(argv)
    if a.rekey:
        return rekey(Path(a.rekey), Path(a.out), a.from_version, a.with_shapes, a.verify)
    return pack(Path(a.cache), Path(a.out), a.with_shapes)


if __name__ == "__main__":
    raise SystemExit(main())
