"""The paper's figures over seeds: the experiments (experiment.py, one module per experiment,
listed by name in registry.py; beyond the paper, the radio and adversary experiments,
beyond_paper.py), their rows, figures and results.md row (rows.py, plotting.py,
results_md.py), the cached parallel sweep that runs them (sweep), its optional Dask
executor (dask_executor) and the statistics of the verdicts (stats)."""
