"""Pack the sweep cache's current runs into docs/results/runs-cache-v<CACHE_VERSION>.tar.xz.

Why: a fresh checkout has no runs/cache (it is git-ignored), and the paper's figures take
CPU-hours; the archive lets `dsa experiment NAME --seeds 50` resume where the last sweep
stopped. Only runs whose file name is still their spec's key are packed (a run cached before
a behaviour revision, deploy/experiments/sweep.BEHAVIOUR_REVISIONS, is stale and left out), and the
150-robot shape runs are left out by default (10 MB each; their figure needs only 3 seeds).

    python tools/pack_cache.py                 # runs/cache -> docs/results/runs-cache-v3.tar.xz
    mkdir -p runs/cache && tar xJf docs/results/runs-cache-v3.tar.xz -C runs/cache   # restore

(v3 is CACHE_VERSION 3; an archive of an older version holds only stale runs: delete it.)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.experiments.sweep import CACHE_VERSION, spec_key


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", default=str(ROOT / "runs" / "cache"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / f"runs-cache-v{CACHE_VERSION}.tar.xz"))
    ap.add_argument("--with-shapes", action="store_true", help="also pack the shapes runs")
    a = ap.parse_args(argv)
    kept, stale, skipped = [], 0, 0
    for f in sorted(Path(a.cache).glob("*.json")):
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            stale += 1
            continue
        spec = rec.get("spec") or {}
        if spec_key(spec) != f.stem:
            stale += 1
            continue
        if spec.get("scenario") == "shapes" and not a.with_shapes:
            skipped += 1
            continue
        kept.append(f)
    out = Path(a.out)
    tmp = out.with_name(out.name + ".tmp")  # written whole, then renamed: an interrupted pack loses no archive
    with tarfile.open(tmp, "w:xz", preset=9) as tar:
        for f in kept:
            tar.add(f, arcname=f.name)
    os.replace(tmp, out)
    size = Path(a.out).stat().st_size
    print(f"{len(kept)} runs -> {a.out} ({size / 1e6:.1f} MB); {stale} stale or unreadable and "
          f"{skipped} shapes runs left out")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
