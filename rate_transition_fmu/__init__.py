"""Rate transition between the controller's U[1..n] (every T_y) and the plant's u (every step).

For co-simulation masters that only connect variables and step each FMU at
its own rate (libcosim, OSP). See README.md for the delay it adds.
"""
