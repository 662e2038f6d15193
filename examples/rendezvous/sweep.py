"""The example's figures over 20 seeds: rendezvous against DSA-RW (10 robots, 25 m^2, 200 s)."""
import dsa
from dsa.experiments.stats import median_ci

if __name__ == "__main__":
    base = {"robots": 10, "arena": 5.0, "duration": 200.0, "metric": ["rendezvous_spread"]}
    sw = dsa.sweep(base, grid={"behaviour": ["rendezvous", "rw"]}, seeds=20, workers=2, progress=False)
    assert len(sw) == 40 and sw.failed == 0
    tm = {(r["spec"]["behaviour"], r["spec"]["seed"]): r["result"]["tick_metrics"]["rendezvous_spread"] for r in sw.records}
    for col, unit, fmt in (("spread_m", " m", "{:.2f}"), ("within_0.5m", "", "{:.2f}")):
        f = {k: v[col]["final"] for k, v in tm.items()}
        for b in ("rendezvous", "rw"):
            print(f"{col} {b:>10}: {median_ci([f[b, s] for s in sw.seeds]).format(fmt, unit=unit)}")
        d = median_ci([f["rendezvous", s] - f["rw", s] for s in sw.seeds])
        print(f"{col} paired difference (rendezvous - rw): {d.format('{:+.2f}', unit=unit)}; "
              f"rendezvous below rw on {sum(f['rendezvous', s] < f['rw', s] for s in sw.seeds)} of 20 seeds")
    t = sw.summary("t_conv_s")
    for b, med, lo, hi, n, runs in zip(*(t[k] for k in ("behaviour", "median", "low", "high", "n", "runs"))):
        print(f"t_conv {b:>10}: {med:.0f} s [{lo:.0f}, {hi:.0f}], {n} of {runs} converged")
