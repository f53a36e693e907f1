"""Options fixed when the rate-transition FMU is built (scripts/build_fmus.py --controller-n N).

The build overwrites this file in the FMU's copy of the package.
"""

#: Number of inputs U[1]..U[N_INPUTS]; equal to the controller's built n.
N_INPUTS = 4
