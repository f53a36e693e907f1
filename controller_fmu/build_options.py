"""Options fixed when the controller FMU is built (scripts/build_fmus.py --controller-n N).

The build overwrites this file in the FMU's copy of the package.
"""

#: Number of outputs U[1]..U[N_BUILT]: the largest T_y / T_u the FMU supports.
N_BUILT = 4
