"""Studies: a base scenario over a grid of parameters, many seeds, on Dask, with intervals.

- :mod:`.definition`: the study file (TOML), validated into cells, methods and seeds;
- :mod:`.sweep`: the runs on a Dask cluster, each stored exactly once;
- :mod:`.store`: the SQLite store of one row per run;
- :mod:`.stats`: intervals and paired tests of the runs, checked against scipy;
- :mod:`.summary` and :mod:`.figures`: ``summary.md``, ``summary.json`` and
  the figures of a study.
"""
