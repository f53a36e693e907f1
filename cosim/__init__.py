"""The co-simulation driver: runs the FMUs at their own rates, reproduces the paper, runs studies.

The parts, each a package with one job:

- :mod:`cosim.host`: the FMI host side: the fmpy wrapper, the multirate
  schedule, the one closed loop over a small set/get/step protocol, and its
  two engines (the FMUs through fmpy, the plain-Python cores in process);
- :mod:`cosim.paper`: the paper's scenarios, metrics, claims and figures,
  the scenario runner, and the two plants side by side;
- :mod:`cosim.studies`: studies over parameter grids and seeds: their
  definition, the results store, the statistics, the summary, its figures,
  and the sweep on Dask;
- :mod:`cosim.export`: the closed loop as system files for other masters
  (SSP, OSP) and a runner of them in libcosim;
- :mod:`cosim.provenance`: what produced a result (versions, commit, FMUs);
- :mod:`cosim.report`: ``report.md``, one module per section (the paper's
  claims, the studies' verdicts, the nonlinear plant, the settling mode, each
  scenario), and the README's copies of its table and of Fig. 13;
- :mod:`cosim.layout`: the names of every folder and file of ``out/``;
- :mod:`cosim.cli`: the command line (``cosim``, ``python -m cosim``).

Which FMUs there are and where they are built is :mod:`fmu_build.catalogue`.
"""
