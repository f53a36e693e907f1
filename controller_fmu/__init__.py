"""The multirate discrete-valued MPC controller: design, laws, estimator, FMU.

The numerical cores are plain Python, on the shared model of
:mod:`table_model` (it imports no plant code):

- :mod:`.variables`: the FMU's variables, defaults, bounds and checks (plain
  data, the one definition for both builds and the core);
- :mod:`.design`: the LQ gains, the Lyapunov matrix and the lifted model
  (Eq. 2-12);
- :mod:`.laws`: the three-valued quantizer, the conventional law, the
  paper's gradient search and the exact search (Eq. 6, 15, 19-20);
- :mod:`.estimator`: the Kalman filter (Eq. 22-26);
- :mod:`.interpretations`: the paper's open points, each a parameter;
- :mod:`.controller`: the settings and the controller, one decision per
  measurement; :mod:`.parameters`: the settings from FMU parameters;
- :mod:`.slave`: the pythonfmu FMU glue; ``native/``: the controller in C.
"""
