"""The nonlinear (physical) plant: its model, integrator, parameter table, FMU and C twin.

- :mod:`.plant`: the physical model of the table (air spring, buffer tank,
  ISO 6358 valves), its parameters derived from the identified model, and
  the simulator (``docs/nonlinear_model.md``);
- :mod:`.exponential`: its adaptive exponential Rosenbrock integrator;
- :mod:`.physical`: the physical parameters' units, ranges and joint rules
  (the variable table of :mod:`plant_fmu.variables` reads them);
- :mod:`.slave`: the ``PneumaticIsolationTableNonlinear`` FMU (pythonfmu);
- ``native/model.c``: the same FMU in C99; ``README.md``: the FMU's readme,
  with its reference results beside it.

The linear plant's simulator, sensors, noise and FMU base class are the
package's (:mod:`plant_fmu`); the plants built from FMU parameters are
:mod:`plant_fmu.parameters`'.
"""
