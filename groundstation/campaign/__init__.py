"""Campaigns: many scenario flights (scenarios x controllers x solvers x seeds x dispersed
vehicles) on Dask, with per-group statistics and paired comparisons (``gcs campaign``).

Modules: ``spec`` (the TOML spec, the seeded draws, run ids; pure), ``params`` (the parameter
names and defaults, from the programs' tables), ``stats`` (summary and bootstrap; pure numpy),
``worker`` (one run on a Dask worker), ``engine`` (the cluster, results.jsonl, retries,
resume), ``report`` (summary.md/json, plots), ``cli`` (the typer sub-app).
"""
