"""`dsa experiment`: every registered figure runs end to end on its smoke preset and writes a
CSV (one row per run), a PNG and its docs/results.md row, without touching anyone's text."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from dsa.cli import main
from dsa.experiments.experiment import parse_set
from dsa.experiments.registry import EXPERIMENTS, get_experiment
from dsa.experiments.results_md import upsert_results_md
from dsa.protocol.errors import SettingsError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(tmp_path, *args: str) -> int:
    return main(["experiment", *args, "--preset", "smoke", "--workers", "1", "--cache", str(tmp_path / "cache"),
                 "--out", str(tmp_path / "out"), "--results-md", str(tmp_path / "results.md")])


PAPER = {"conv-vs-tmessage", "density", "beta", "shapes", "logistics-velocity", "logistics-carriers"}
BEYOND = {"radio-loss", "radio-latency", "radio-budget", "adversaries"}  # issue 19: not in the paper


def test_every_paper_figure_is_registered():
    assert set(EXPERIMENTS) == PAPER | BEYOND
    for e in EXPERIMENTS.values():
        assert {"smoke", "quick", "full"} <= set(e.presets)
        if e.name in BEYOND:
            assert e.presets["full"]["seeds"] == 20  # the seed count
        elif e.name != "shapes":  # the paper's shape figure is one run
            assert e.presets["full"]["seeds"] == 50  # the paper's seed count


# radio-latency and radio-budget share radio-loss's specs, rows, plot and summary (only their grid
# axis differs): one of the three runs end to end, which keeps the CI budget
@pytest.mark.parametrize("name", sorted(set(EXPERIMENTS) - {"radio-latency", "radio-budget"}))
def test_smoke_preset_writes_csv_png_and_results_row(tmp_path, name):
    md = tmp_path / "results.md"
    md.write_text("# Results\n\nThe lead's analysis of what limits convergence.\n")
    assert _run(tmp_path, name) == 0
    e = get_experiment(name)
    rows = list(csv.DictReader((tmp_path / "out" / name / "smoke.csv").open()))
    assert len(rows) == len(e.specs(e.grid("smoke")))  # one row per run
    assert {"seed", "status"} <= set(rows[0])
    assert (tmp_path / "out" / name / "smoke.png").read_bytes()[:8] == PNG_MAGIC
    text = md.read_text()
    assert "The lead's analysis of what limits convergence." in text
    tag = f"<!-- dsa-experiment:{name}:smoke -->"
    assert text.count(tag) == 1
    row = next(line for line in text.splitlines() if tag in line)
    assert f"`dsa experiment {name} --preset smoke`" in row
    assert f"](out/{name}/smoke.png)" in row  # relative to results.md
    # a rerun comes from the cache and rewrites its row in place, not a second one
    assert _run(tmp_path, name) == 0
    assert md.read_text().count(tag) == 1


def test_upsert_keeps_other_text_and_rows(tmp_path):
    md = tmp_path / "r.md"
    upsert_results_md(md, "| a | b | <!-- dsa-experiment:x:quick -->")
    md.write_text(md.read_text() + "\n## Notes by hand\n\nkept\n")
    upsert_results_md(md, "| c | <!-- dsa-experiment:y:quick -->")
    upsert_results_md(md, "| a2 | <!-- dsa-experiment:x:quick -->")
    text = md.read_text()
    assert "| a2 |" in text and "| a |" not in text and "| c |" in text and "kept" in text
    lines = text.splitlines()
    row_a2 = lines.index("| a2 | <!-- dsa-experiment:x:quick -->")
    assert lines.index("| c | <!-- dsa-experiment:y:quick -->") == row_a2 + 1


def test_set_and_seeds_override_the_grid(tmp_path):
    e = get_experiment("conv-vs-tmessage")
    g = e.grid("smoke")
    g = e.grid("smoke", parse_set(["t_message=0.2", "duration=3"], g))
    assert g["t_message"] == [0.2] and g["duration"] == 3.0
    with pytest.raises(SettingsError, match="no grid parameter"):
        parse_set(["nope=1"], g)
    assert _run(tmp_path, "density", "--seeds", "2", "--set", "robots=4") == 0
    rows = list(csv.DictReader((tmp_path / "out" / "density" / "smoke.csv").open()))
    assert [(r["robots"], r["seed"]) for r in rows] == [("4", "1"), ("4", "2")]
    assert "`dsa experiment density --preset smoke --seeds 2 --set robots=4`" in (tmp_path / "results.md").read_text()


def test_list_and_unknown_names(capsys, tmp_path):
    assert main(["experiment", "--list"]) == 0
    out = capsys.readouterr().out
    for name in EXPERIMENTS:
        assert name in out
    assert _run(tmp_path, "fig-99") == 2
    assert "unknown experiment 'fig-99'" in capsys.readouterr().err


def test_cached_only_writes_from_what_is_done(tmp_path):
    assert _run(tmp_path, "density", "--cached-only") == 2  # nothing cached yet: a one-line error
    assert _run(tmp_path, "density") == 0
    assert _run(tmp_path, "density", "--cached-only", "--seeds", "2") == 0  # seed 2 never ran
    rows = list(csv.DictReader((tmp_path / "out" / "density" / "smoke.csv").open()))
    assert len(rows) == 2 and {r["seed"] for r in rows} == {"1"}
    assert "(only 2 of 4 runs finished)" in (tmp_path / "results.md").read_text()


def _docs_snapshot() -> dict[str, bytes]:
    from dsa.cli.experiment import project_root

    docs = project_root() / "docs"
    files = [docs / "results.md", *sorted((docs / "results").rglob("*"))]
    return {str(p): p.read_bytes() for p in files if p.is_file()}


def test_default_output_is_a_folder_of_the_users_own(tmp_path, monkeypatch, capsys):
    """No --out: ./dsa-results/NAME/ gets the CSV, the PNG and a results.md with the row; the
    project's tracked docs are not touched."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    before = _docs_snapshot()
    assert main(["experiment", "density", "--preset", "smoke", "--workers", "1", "--cache", str(tmp_path / "cache"),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = work / "dsa-results" / "density"
    assert (d / "smoke.csv").is_file() and (d / "smoke.png").read_bytes()[:8] == PNG_MAGIC
    row = next(line for line in (d / "results.md").read_text().splitlines()
               if "<!-- dsa-experiment:density:smoke -->" in line)
    assert "[PNG](smoke.png)" in row and "[CSV](smoke.csv)" in row  # links beside the fragment
    assert out["results_md"] == str(Path("dsa-results") / "density" / "results.md")
    assert _docs_snapshot() == before


def test_update_docs_writes_the_projects_results_page(tmp_path, monkeypatch):
    from dsa.cli import experiment as cli

    checkout = tmp_path / "checkout"
    (checkout / "docs").mkdir(parents=True)
    (checkout / "docs" / "results.md").write_text("# Results\n\nWritten by hand, kept.\n")
    monkeypatch.setattr(cli, "project_root", lambda: checkout)
    monkeypatch.chdir(tmp_path)
    assert main(["experiment", "density", "--preset", "smoke", "--workers", "1", "--cache", str(tmp_path / "cache"),
                 "--update-docs"]) == 0
    assert (checkout / "docs" / "results" / "density" / "smoke.png").read_bytes()[:8] == PNG_MAGIC
    text = (checkout / "docs" / "results.md").read_text()
    assert "Written by hand, kept." in text
    assert "](results/density/smoke.png)" in text and text.count("<!-- dsa-experiment:density:smoke -->") == 1
    assert not (tmp_path / "dsa-results").exists()


def test_output_problems_fail_before_any_run(tmp_path, monkeypatch, capsys):
    from dsa.cli import experiment as cli

    cache = tmp_path / "cache"
    base = ["experiment", "density", "--preset", "smoke", "--workers", "1", "--cache", str(cache)]
    with pytest.raises(SystemExit) as exc:  # argparse: the two say different things
        main([*base, "--update-docs", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    monkeypatch.setattr(cli, "project_root", lambda: tmp_path / "site-packages")
    assert main([*base, "--update-docs"]) == 2
    assert "needs the project's source checkout" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main([*base, "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dsa experiment: cannot write results to") and err.count("\n") == 1
    assert not cache.exists()  # nothing ran


def test_project_root_is_this_checkout():
    from dsa.cli.experiment import project_root

    assert (project_root() / "docs" / "results.md").is_file()
    assert (project_root() / "pyproject.toml").is_file()


# --- verdicts: every comparison with the paper carries an interval or a test -------------------


def _lognormal(seed: int, median: float, n: int = 40) -> list[float]:
    import numpy as np

    return list(np.random.default_rng(seed).lognormal(np.log(median), 0.35, n))


def _log_rows(rw_median: float, ke_median: float, carriers=(2, 5, 10)) -> list[dict]:
    rows = []
    for c in carriers:
        for b, median in (("rw", rw_median), ("ke", ke_median)):
            for s, v in enumerate(_lognormal(100 * c + (b == "ke"), median), 1):
                rows.append({"behaviour": b, "carriers": c, "seed": s, "status": "ok", "s_error_mean_m": v})
    return rows


def test_logistics_verdict_gives_the_gain_its_interval_and_test():
    e = get_experiment("logistics-carriers")
    grid = e.grid("full")
    ours, verdict = e.summarise(_log_rows(0.30, 0.30 * 0.54), grid)
    assert verdict.startswith("**match**"), verdict
    assert "at 10 carriers and 0.01 m/s ke is" in verdict and "% [95 % CI " in verdict
    assert "ke is 48 % [95 % CI 40, 55] better (Mann-Whitney p < 0.0001" in verdict
    assert "paper: 38 %, outside the interval" in verdict
    assert ours.count("Mann-Whitney p") == 3  # one test per point
    _, verdict = e.summarise(_log_rows(0.30, 0.30 * 0.62), grid)
    assert verdict.startswith("**match**") and "paper: 38 %, inside the interval" in verdict


def test_a_difference_within_the_noise_is_not_a_match():
    """Two samples of 40 that differ by a few per cent by chance: the verdict must not call it."""
    e = get_experiment("logistics-carriers")
    _, verdict = e.summarise(_log_rows(0.30, 0.30 * 0.976), e.grid("full"))
    assert not verdict.startswith("**match**"), verdict
    assert "undecided" in verdict or verdict.startswith("**no match**")


def _conv_rows(median_by_robots: dict[int, float], t_message: float = 0.1) -> list[dict]:
    return [{"robots": n, "arena": round((n / 0.4) ** 0.5, 4), "t_message": t_message, "seed": s, "status": "ok",
             "t_conv_s": v} for n, m in median_by_robots.items() for s, v in enumerate(_lognormal(n, m), 1)]


def test_convergence_verdict_tests_the_median_against_60_s():
    e = get_experiment("conv-vs-tmessage")
    grid = {**e.grid("full"), "robots": [4, 10, 20], "t_message": [0.1]}
    ours, verdict = e.summarise(_conv_rows({4: 40.0, 10: 88.0, 20: 160.0}), grid)
    assert "NO: 25 m^2: median t_conv 8" in verdict and "[95 % CI " in verdict  # the interval is above 60 s
    assert "yes: t_conv grows with arena area (each step: one-sided Mann-Whitney p" in verdict
    assert "25 m^2: median " in ours
    _, verdict = e.summarise(_conv_rows({4: 30.0, 10: 59.0, 20: 120.0}), grid)
    assert "undecided: 25 m^2: median t_conv 5" in verdict  # 59 s with this spread: the interval holds 60 s


def test_beta_verdict_needs_enough_runs_for_more_than_95_percent():
    e = get_experiment("beta")
    grid = e.grid("quick")
    rows = [{"status": "ok", "area_m2": 4.0, "t_met_half_mean_s": 30.0, "t_conv_s": 60.0,
             "proxy_after_conv_fraction": 1.0, "beta_needed": 2.0} for _ in range(18)]
    _, verdict = e.summarise(rows, grid)
    assert verdict.startswith("**undecided**") and "100 % [95 % CI 81, 100] of 18 runs" in verdict
    _, verdict = e.summarise(rows * 20, grid)  # 360 of 360
    assert verdict.startswith("**match**")


def test_radio_rows_say_which_half_of_the_exchange_was_lost(tmp_path):
    """lost_<type>_fraction follows the radio: about the set loss under independent loss, and
    nothing lost (but a packet whose peer left range) on the perfect radio."""
    assert _run(tmp_path, "radio-loss", "--set", "loss=0.0,0.5", "--set", "duration=30") == 0
    rows = list(csv.DictReader((tmp_path / "out" / "radio-loss" / "smoke.csv").open()))
    by_loss = {float(r["loss"]): r for r in rows if float(r["burst_fraction"]) == 0.0}
    assert set(by_loss) == {0.0, 0.5}
    for kind in ("gbp_request", "gbp_response"):
        assert float(by_loss[0.0][f"lost_{kind}_fraction"]) < 0.05
        assert abs(float(by_loss[0.5][f"lost_{kind}_fraction"]) - 0.5) < 0.1
    assert by_loss[0.0]["lost_knowledge_request_fraction"] == ""  # never sent in this scenario
