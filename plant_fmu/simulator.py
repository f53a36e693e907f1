"""Exact simulation of the table with delayed, zero-order-held air flow.

Between communication points the plant is linear and time invariant with
piecewise-constant inputs, so it is integrated exactly by matrix exponentials:
a step is split wherever the delayed flow ``u(t - L)`` changes or the impulse
acts, and each piece uses the exact ZOH transition of its length. Results are
therefore independent of how the master chops time into steps, and ``L`` need
not be a multiple of any step size.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from table_model.discretization import c2d_zoh
from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, TRANSPORT_DELAY,
                               continuous_matrices)

__all__ = ["DelayLine", "PlantSimulator", "step_events", "TIME_TOLERANCE", "MAX_PIECE", "MAX_STEP"]

#: Event times closer than this [s] to a communication point are taken to be
#: at that point, so float round-off in tick times never creates slivers.
TIME_TOLERANCE = 1e-9

#: Longest piece integrated with one matrix exponential [s]; longer pieces are
#: split into equal parts (expm of the stiff, badly scaled matrix loses accuracy
#: over hundreds of seconds and overflows over millions).
MAX_PIECE = 10.0
#: Longest step accepted [s] (1000 pieces).
MAX_STEP = 1000 * MAX_PIECE


def step_events(sim, t_end, u):
    """Hold ``u`` from ``sim.t`` and list where the step to ``t_end`` must be cut.

    The cuts are the delayed input's edges and the impulse, if it falls inside
    the step; a plant integrates piece by piece between them.

    Parameters
    ----------
    sim : object
        A plant simulator with ``t``, ``delay_line`` (:class:`DelayLine`),
        ``impulse_time`` and ``impulse_applied``.
    t_end : float
        End of the step [s].
    u : float
        Command held from ``sim.t`` [kg/s].

    Returns
    -------
    points : list of float
        Ends of the pieces [s], increasing, the last one ``t_end``.
    impulse_here : bool
        Whether the impulse acts within the step (at its end, at the latest).
    """
    sim.delay_line.hold(sim.t, u)
    events = sim.delay_line.delayed_changes(sim.t, t_end)
    impulse_here = (not sim.impulse_applied
                    and sim.impulse_time <= t_end + TIME_TOLERANCE)
    if impulse_here and sim.impulse_time < t_end - TIME_TOLERANCE:
        events.append(max(sim.impulse_time, sim.t))
    return sorted(set(events)) + [t_end], impulse_here


class DelayLine:
    """Zero-order-hold signal history, read back after a transport delay.

    Stores only the times at which the held value changed, and forgets the
    entries that can no longer be read, so its length is bounded by the number
    of changes within one delay.

    Parameters
    ----------
    delay : float
        Transport delay L [s], ``L >= 0``.
    initial : float
        Value of the signal before any :meth:`hold` call.
    """

    def __init__(self, delay, initial=0.0):
        if not (math.isfinite(delay) and delay >= 0):
            raise ValueError(f"delay L must be >= 0 s, got {delay!r}")
        self.delay = float(delay)
        self._times = deque([-math.inf])
        self._values = deque([float(initial)])

    def __len__(self):
        return len(self._times)

    def hold(self, t, value):
        """Hold ``value`` from time ``t`` [s] on (``t`` not before the last hold)."""
        value = float(value)
        if t < self._times[-1] - TIME_TOLERANCE:
            raise ValueError(f"hold at t = {t!r} s is before the last hold at {self._times[-1]!r} s")
        if abs(t - self._times[-1]) <= TIME_TOLERANCE:
            self._values[-1] = value        # re-set at the same instant: last write wins
            if len(self._values) > 1 and self._values[-2] == value:
                self._times.pop()
                self._values.pop()
        elif value != self._values[-1]:
            self._times.append(float(t))
            self._values.append(value)

    def delayed_value(self, t):
        """Delayed signal ``u(t - L)`` at time ``t`` [s], right-continuous."""
        s = t - self.delay + TIME_TOLERANCE
        for i in range(len(self._times) - 1, -1, -1):
            if self._times[i] <= s:
                return self._values[i]
        return self._values[0]

    def delayed_changes(self, t_start, t_end):
        """Times in ``(t_start, t_end)`` at which ``u(t - L)`` changes [s].

        Times within :data:`TIME_TOLERANCE` of either end are left out: they
        belong to the end point.
        """
        lo = t_start + TIME_TOLERANCE
        hi = t_end - TIME_TOLERANCE
        return [tk + self.delay for tk in self._times if lo < tk + self.delay < hi]

    def forget_before(self, t):
        """Drop entries that cannot affect ``u(s - L)`` for any ``s >= t``."""
        horizon = t - self.delay - TIME_TOLERANCE
        while len(self._times) > 1 and self._times[1] <= horizon:
            self._times.popleft()
            self._values.popleft()

    def state(self):
        """The stored history as ``(times, values)`` lists (for saved states)."""
        return list(self._times), list(self._values)

    def set_state(self, times, values):
        """Restore a history from :meth:`state`."""
        if len(times) != len(values) or not times:
            raise ValueError("delay line state needs equally long, non-empty times and values")
        self._times = deque(float(t) for t in times)
        self._values = deque(float(v) for v in values)


class _TransitionCache:
    """Exact ZOH transitions of ``dx/dt = A x + B u + E f``, keyed by the step length.

    Returns ``(Phi, Gamma_u, Gamma_f)`` with ``x(tau) = Phi x + Gamma_u u + Gamma_f f``.
    """

    def __init__(self, A, B, E, max_entries=512):
        self.A = A
        self.G = np.hstack([B, E])
        self.max_entries = max_entries
        self._cache = {}

    def __call__(self, tau):
        hit = self._cache.get(tau)
        if hit is None:
            if len(self._cache) >= self.max_entries:
                self._cache.clear()  # bounded memory; exact lengths recur quickly
            Phi, Gamma = c2d_zoh(self.A, self.G, tau)
            hit = (Phi, Gamma[:, 0].copy(), Gamma[:, 1].copy())
            self._cache[tau] = hit
        return hit


class PlantSimulator:
    """The table of Eq. 1, integrated exactly from communication point to point.

    Parameters
    ----------
    coeffs : PlantCoefficients
        Model coefficients.
    L : float
        Transport delay of the flow [s], ``L >= 0``; need not be a multiple of
        any step size.
    impulse_time : float
        Time [s] at which the impulse acts.
    impulse : float
        Impulse of the dropped ball on the table, acting downward (-z) [N s];
        0 disables it. The velocity jumps by ``-impulse / m``.
    x0 : array_like, shape (4,)
        State at ``t0`` [m, m/s, Pa, Pa].
    t0 : float
        Start time [s]. The flow is zero before ``t0``.

    Notes
    -----
    The state is right-continuous: at ``t = impulse_time`` the reported state
    already includes the velocity jump. An impulse time before ``t0`` is in
    the past and never applied.
    """

    def __init__(self, coeffs=DEFAULT_COEFFICIENTS, L=TRANSPORT_DELAY, impulse_time=1.0,
                 impulse=BALL_DROP_IMPULSE, x0=(0.0, 0.0, 0.0, 0.0), t0=0.0):
        x0 = np.array(x0, dtype=float).reshape(-1)
        if x0.shape != (4,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 4 finite numbers [m, m/s, Pa, Pa], got {x0!r}")
        for name, value in (("impulse_time", impulse_time), ("impulse", impulse), ("t0", t0)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        self.coeffs = coeffs
        A, B, E = continuous_matrices(coeffs)
        self._transition = _TransitionCache(A, B, E)
        self.delay_line = DelayLine(L)
        self.impulse_time = float(impulse_time)
        self.impulse = float(impulse)
        self.t = float(t0)
        self.x = x0
        self.impulse_applied = self.impulse == 0.0 or self.impulse_time < t0 - TIME_TOLERANCE
        if not self.impulse_applied and abs(self.impulse_time - t0) <= TIME_TOLERANCE:
            self._apply_impulse()

    @property
    def L(self):
        """Transport delay [s]."""
        return self.delay_line.delay

    @property
    def u_act(self):
        """Flow acting on the spring now, ``u(t - L)`` [kg/s].

        For ``L = 0`` this is the flow held over the last step: the next one
        is not known until the next :meth:`advance`.
        """
        return self.delay_line.delayed_value(self.t)

    def _kicked(self, x):
        """The state just after the impulse: the velocity jumps by -impulse / m."""
        x = x.copy()
        x[1] -= self.impulse / self.coeffs.m
        return x

    def _apply_impulse(self):
        self.x = self._kicked(self.x)
        self.impulse_applied = True

    def advance(self, t_end, u=0.0, f_d=0.0):
        """Integrate from the current time to ``t_end``.

        Parameters
        ----------
        t_end : float
            End of the step [s], ``t_end > t``.
        u : float
            Air mass flow commanded over ``[t, t_end)`` [kg/s]; it reaches the
            spring ``L`` later.
        f_d : float
            External force on the table over ``[t, t_end)`` [N], undelayed.

        Returns
        -------
        ndarray, shape (4,)
            State at ``t_end`` [m, m/s, Pa, Pa]; a new array each step (do not
            modify it in place).
        """
        if not (math.isfinite(u) and math.isfinite(f_d)):
            raise ValueError(f"inputs must be finite, got u = {u!r} kg/s, f_d = {f_d!r} N")
        if not (math.isfinite(t_end) and t_end > self.t):
            raise ValueError(f"t_end = {t_end!r} s must be after the current time {self.t!r} s")
        if t_end - self.t > MAX_STEP:
            raise ValueError(f"a step of {t_end - self.t!r} s is longer than the {MAX_STEP:g} s "
                             f"the plant integrates exactly in one step; take shorter steps")
        t_start = self.t
        line = self.delay_line
        points, impulse_here = step_events(self, t_end, u)

        x = self.x
        applied = self.impulse_applied
        seg_start = t_start
        for seg_end in points:
            tau = seg_end - seg_start
            if tau > 0.0:
                pieces = 1 if tau <= MAX_PIECE else math.ceil(tau / MAX_PIECE)
                Phi, Gu, Gf = self._transition(tau / pieces)
                u_seg = line.delayed_value(seg_start)
                for _ in range(pieces):
                    x = Phi @ x
                    if u_seg:                  # valves closed most of the time: skip
                        x = x + Gu * u_seg
                    if f_d:
                        x = x + Gf * f_d
            seg_start = seg_end
            if impulse_here and not applied and seg_end >= self.impulse_time - TIME_TOLERANCE:
                x = self._kicked(x)
                applied = True
        if not math.isfinite(x @ x):
            # Only extreme coefficients get here; keep the last good state.
            raise ValueError(f"the state would become non-finite at t = {t_end!r} s "
                             f"(x = {x.tolist()}); check the model coefficients")
        self.x, self.impulse_applied = x, applied
        self.t = float(t_end)
        self.delay_line.forget_before(self.t)
        return self.x
