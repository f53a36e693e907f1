"""The paper, reproduced: its scenarios, metrics and claims, the runs, the figures.

- :mod:`.scenarios`: the paper's figures and tables as runs to make (data);
- :mod:`.metrics`: RMSE, convergence time and the other measures of a run;
- :mod:`.runner`: every case and repetition of a scenario, written atomically
  with its provenance;
- :mod:`.claims`: every claim of the paper judged on the runs;
- :mod:`.figures`: one PNG per paper figure;
- :mod:`.plant_comparison`: the linear and the physical plant side by side
  under large signals.
"""
