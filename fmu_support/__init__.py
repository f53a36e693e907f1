"""FMI 2.0 glue shared by the project's FMUs, shipped inside each of them.

- :mod:`.variables`: the declarative variable tables (units, bounds, checks)
  every FMU writes its interface with, for both builds;
- :mod:`.model_description`: modelDescription.xml from a table;
- :mod:`.slave` and its helpers: the FMI state machine and error policy of
  the pythonfmu builds (saved states, pythonfmu's workarounds, the host's
  logger, BLAS threads);
- ``native/``: the one C FMI layer of the native builds.

Nothing in here does numerics; the numerical cores import only the plain
variable tables, never pythonfmu. Building the FMUs is :mod:`fmu_build`.
"""
