"""The closed loop as one FMU: the linear plant and the multirate MPC controller in C.

- :mod:`.variables`: the interface, made of the plant's and the controller's
  tables (their entries, checks and texts as they are);
- :mod:`.table`: the class that the native build reads the table from
  (``fmu_build/native_build.py``); the FMU has no pythonfmu build;
- ``native/``: the model, which compiles the plant's and the controller's own
  ``model.c`` in as parts and steps them as the co-simulation master does.
"""
