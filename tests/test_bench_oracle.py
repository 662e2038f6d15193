"""`dsa bench oracle` runs end to end (one JSON object on stdout, progress on stderr, the table
from the same figures), and says what to install when gtsam is missing. One small run serves
every check (CI budget)."""

from __future__ import annotations

import contextlib
import io
import json
import sys

import pytest

from dsa import cli
from dsa.bench.oracle import format_table

SMALL = ["--seeds", "1", "--robots", "3", "--arena", "2", "--duration", "6", "--max-rounds", "100"]
"""A young graph (weak anchors) that 100 rounds do not settle: the figures' correctness is
tests/test_gtsam_oracle.py's business, this is the command's."""


@pytest.fixture(scope="module")
def small_run() -> tuple[int, str, str]:
    """One small `dsa bench oracle --json` in-process: (exit code, stdout, stderr)."""
    pytest.importorskip("gtsam", reason="dsa bench oracle needs gtsam (pip install -e '.[test]')")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["bench", "oracle", *SMALL, "--json"])
    return rc, out.getvalue(), err.getvalue()


def test_bench_oracle_prints_one_json_object(small_run):
    rc, stdout, stderr = small_run
    assert rc == 0, stderr
    out = json.loads(stdout)
    assert "seed 1: 100 rounds (not converged)" in stderr  # progress on stderr
    (seed,) = out["seeds"]
    assert seed["rounds"] == 100 and not seed["converged"] and out["pooled"]["not_converged"] == 1
    assert len(seed["rows"]) == seed["variables"] == 3 * 10
    worst = max(r["mean_error_m"] for r in seed["rows"])
    assert out["pooled"]["mean_error_max_m"]["fixed_point"]["max"] == pytest.approx(worst)
    assert out["pooled"]["loopy_variables"] + out["pooled"]["tree_variables"] == 30


def test_bench_oracle_table_has_a_row_per_seed_and_the_pooled_figures(small_run):
    out = json.loads(small_run[1])
    table = format_table(out).splitlines()
    assert table[0] == "GBP against GTSAM: 3 robots, 2 m arena, graph held after 6 s, 1 seeds"
    (row,) = [ln for ln in table if ln.split()[:1] == ["1"]]
    assert row.split()[1:5] == [str(out["seeds"][0]["variables"]), str(out["seeds"][0]["observations"]),
                                str(out["seeds"][0]["robots_linked"]), "100*"]
    assert "pooled over seeds (1 not converged: *)" in table
    assert sum("median" in ln for ln in table) == 9  # every pooled figure present


def test_bench_oracle_without_gtsam_says_what_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gtsam", None)  # `import gtsam` raises ImportError
    assert cli.main(["bench", "oracle", "--seeds", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install gtsam" in err
