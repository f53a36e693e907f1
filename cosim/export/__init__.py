"""The closed loop for other masters: SSP and OSP system files, a libcosim runner, a microcontroller.

- :mod:`.systems`: an SSP 1.0 file and OSP system structures from the
  scenario definitions, each with the delay its kind of master adds;
- :mod:`.libcosim`: runs an OSP system structure in libcosim and records the plant;
- :mod:`.target`: the controller and the closed loop on an emulated Cortex-M
  (processor in the loop: docs/embedded.md), compared with the host's FMUs.
"""
