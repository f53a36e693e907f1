"""The FMI host side: the fmpy wrapper, the schedule, the one closed loop and its engines.

- :mod:`.fmi`: a thin, name-based wrapper of fmpy's FMI 2.0 calls (with the
  loop's raw ctypes fast path);
- :mod:`.errors`: its exceptions and the Ctrl-C guard, importable without fmpy;
- :mod:`.schedule`: the multirate schedule, time as integer ticks;
- :mod:`.interface`: the variables the loop connects, and the role checks;
- :mod:`.loop`: the closed loop, once, over a small set/get/step protocol;
- :mod:`.fmus` and :mod:`.inprocess`: the loop's adapters of FMU instances
  (through fmpy) and of the plain-Python cores;
- :mod:`.native_loop`: the same loop in C (``native/cosim_loop.c``) over the
  native FMUs' own FMI functions, a whole run per call;
- :mod:`.engines`: the three engines (``c``, ``fmu``, ``inprocess``) behind one
  ``run`` call.
"""
