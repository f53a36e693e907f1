"""FMI 2.0 glue shared by the project's FMUs, shipped inside each of them.

- :mod:`.variables`: the declarative variable tables (units, bounds, checks)
  every FMU writes its interface with, for both builds;
- :mod:`.model_description`: modelDescription.xml from a table;
- :mod:`.slave`: the FMI state machine and error policy of the pythonfmu
  builds, with :mod:`.fmi_states` (the states and the refusals),
  :mod:`.saved_state` (fmi2Get/SetFMUstate and serialization) and
  :mod:`.threads` (BLAS threads);
- :mod:`.pythonfmu_070`: every runtime workaround for pythonfmu 0.7.0's C
  layer (keeping an instance alive through an exception, the GUID check, the
  host's log-category selection, never-raising state serialization), to be
  deleted when pythonfmu is upgraded;
- ``native/``: the one C FMI layer of the native builds.

Nothing in here does numerics; the numerical cores import only the plain
variable tables, never pythonfmu. Building the FMUs is :mod:`fmu_build`.
"""
