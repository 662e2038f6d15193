"""bench/first_compile.py: fresh processes on a cache directory of their own, removed after."""

from __future__ import annotations

import os
import tempfile

import pytest

from bench import first_compile as fc


@pytest.fixture
def caches(monkeypatch) -> list[str]:
    """The cache directories the bench makes, recorded; the kernels stay Python (the plumbing,
    not a 20 s compile)."""
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    made: list[str] = []
    real = tempfile.mkdtemp

    def mkdtemp(**kw) -> str:
        made.append(real(**kw))
        return made[-1]

    monkeypatch.setattr(fc.tempfile, "mkdtemp", mkdtemp)
    return made


def test_each_repeat_times_two_processes_on_its_own_cache_and_removes_it(caches, capsys) -> None:
    r = fc.first_compile(2)
    assert len(caches) == 4 and len(set(caches)) == 4 and not any(os.path.exists(d) for d in caches)
    assert r["compiled"] is False
    assert len(r["firmware_s"]) == len(r["batched_s"]) == len(r["load_s"]) == len(r["whole_s"]) == 2
    assert all(0 < s < 120 for s in r["firmware_s"] + r["batched_s"] + r["load_s"] + r["whole_s"])
    assert fc.main(["--repeats", "1"]) == 0
    assert "no compiler" in capsys.readouterr().out


def test_alone_times_one_process_more_per_repeat(caches) -> None:
    r = fc.first_compile(1, alone=True)
    assert len(caches) == 3 and not any(os.path.exists(d) for d in caches)
    assert len(r["alone_s"]) == 1 and 0 < r["alone_s"][0] < 120 and r["alone_median_s"] == r["alone_s"][0]
    assert "alone_s" not in fc.first_compile(1)
