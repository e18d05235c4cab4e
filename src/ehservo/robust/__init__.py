"""Robustness at scale: Monte Carlo studies over uncertain plants on Dask, and robust tuning.

uncertainty.py  the ``--vary`` grammar and the ``[uncertainty]`` table
handoff.py      identify's intervals as an ``[uncertainty]`` table (``uncertainty.toml``)
design.py       seeded quasi-random sample (scipy.stats.qmc) and noise seeds
executor.py     the dask.distributed executor (local cluster or a scheduler address)
study.py        chunks of ``simulate_batch`` as tasks, failure bookkeeping, the table
report.py       Parquet table, summary.json, worst-case run.json, figures, SALib sensitivity
tuning.py       robust tuning cost: a statistic over sampled plants (common random numbers)
"""
