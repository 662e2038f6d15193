"""bench/exchange_cost.py times the exchange it claims to: a real request and a real response."""

from __future__ import annotations

from bench.exchange_cost import exchange_cost, main


def test_it_times_an_answer_with_beliefs_and_messages(capsys):
    r = exchange_cost(warmup=20.0, rounds=1, calls=20, seed=3)
    assert r["asked"] >= 1 and r["answered"] > r["asked"]  # the answer carried messages too
    assert 0 < r["answer_us"] < 10_000 and 0 < r["apply_us"] < 10_000
    assert main(["--warmup", "5", "--rounds", "1", "--calls", "5"]) == 0
    assert "answer" in capsys.readouterr().out
