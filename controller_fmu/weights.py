"""The paper's weights of the LQ design: the diagonals of Q of Eq. 17, 21, 27 and 28.

Plain data (no numpy, no scipy), so that code which only declares runs with
them, such as the command line's scenarios, need not load the design's
numerics; :mod:`controller_fmu.design` re-exports both names.
"""

from __future__ import annotations

__all__ = ["PAPER_WEIGHTS", "paper_weights"]

#: Diagonals of Q from the paper: physical states, then the weight of every delay state.
PAPER_WEIGHTS = {
    17: ((1e3, 4e5, 9.5e-6, 9.5e-6), 1e7),     # conventional, simulation (Sec. 5.1.1)
    21: ((1e9, 1e7, 5e-5, 5e-5), 1e7),         # proposed, simulation (Sec. 5.1.2)
    27: ((4e7, 5e6, 1e-6, 1e-6), 10.0),        # conventional, experiment (Sec. 6.3)
    28: ((4e4, 2.6e6, 1e-5, 1e-5), 10.0),      # proposed, experiment (Sec. 6.3)
}


def paper_weights(equation, n_delay_states):
    """Diagonal of Q from the paper's equation 17, 21, 27 or 28.

    Parameters
    ----------
    equation : {17, 21, 27, 28}
    n_delay_states : int
        Number of delay states d of the augmented model; each gets the
        paper's delay weight (all of them are equal in the paper).

    Returns
    -------
    tuple of float, length ``4 + n_delay_states``
    """
    if equation not in PAPER_WEIGHTS:
        raise ValueError(f"the paper gives Q in Eq. {sorted(PAPER_WEIGHTS)}, not Eq. {equation}")
    physical, delay = PAPER_WEIGHTS[equation]
    return tuple(physical) + (delay,) * int(n_delay_states)
