"""The closed loop for other masters: SSP and OSP system files, and a libcosim runner.

- :mod:`.systems`: an SSP 1.0 file and OSP system structures from the
  scenario definitions, each with the delay its kind of master adds;
- :mod:`.libcosim`: runs an OSP system structure in libcosim and records the plant.
"""
