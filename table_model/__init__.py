"""The model both FMUs share: the table's equations and their exact discretization.

The plant FMU simulates this model and the controller FMU designs on it, so
it stands below both and imports neither:

- :mod:`.model`: the identified linear model of Eq. 1, its coefficients (the
  one source of truth), the valve levels, the sensor noise of Eq. 25 and the
  ball-drop impulse;
- :mod:`.discretization`: the exact zero-order-hold discretization (balanced
  matrix exponential) and the delay augmentation of Eq. 2-4;
- :mod:`.timegrid`: whole multiples of a period (delays, step sizes, stop
  times), the one check of them both builds of every FMU use;
- ``native/``: the C twin of the discretization (``dense.c``), compiled into
  the native plant and controller.

This package imports nothing at import time, so that an FMU that only needs
:mod:`.timegrid` (the rate transition) loads no numpy.
"""
