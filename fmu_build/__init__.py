"""Building the FMUs: the catalogue of the project's FMUs, the pythonfmu build, the native build.

- :mod:`.catalogue`: every FMU, its role, its builds, its sources and where
  its file goes; the one list that the builds, the CLI, the studies and the
  tests read.
- :mod:`.python_build`: the pythonfmu build (``build/fmus/``): a private
  copy of the packages an FMU needs, an entry script, a modelDescription.xml
  written from the FMU's variable table.
- :mod:`.native_build`: the native C99 build (``build/fmus/native/``): a
  ``config.h`` generated from the same variable table, the shared FMI layer
  of ``fmu_support/native/`` and the model's C files;
- :mod:`.staging`: what both do alike (the staged packages with their build
  options, the documentation folder, the GUID file).

Nothing of this package is shipped inside an FMU.
"""
