"""FMI 2.0 glue shared by the project's FMUs: variables, state machine, XML, build.

Nothing in here does numerics; the numerical cores never import this package.
"""
