"""The settling mode on a valve whose gain is off the design's: the mechanism, in figures.

Usage: python scripts/settling_gain.py [--out PNG]

Three panels, all from the Python cores (nothing is built or read from disk):

1. The conventional law's closed loop with the Kalman filter, linearized (``u =
   -F x~`` every period: no quantizer, no branch test), against the plant's valve gain
   ``b_u`` relative to the design's: its spectral radius per 20 ms period. Above
   1 (from about x 1.19) the loop is unstable; the quantizer's dead band keeps a
   table at rest quiet until the law fires once.
2. What the law sees of one period of four 5 ms G+ pulses of the mode: its
   ``sigma = -F x_law`` over the next periods, in units of its threshold ``G/2``,
   with the valve 0.7, 1.0 and 1.3 times the design's (the shield's prediction,
   ``controller_fmu.settling.Shield``; tests/test_settling.py checks it against the
   plant simulator to 1e-9).
3. Seed 2 of the robustness grid's cell 15 (``b_u`` x 1.3, the experiment with its
   drawn impulse): z without the mode, with the mode as it was before the shield,
   the banked rest and the stand-down (emulated here by switching the three off),
   and with the mode as it is.

Writes ``docs/figures/settling_gain.png`` (default) and prints the numbers the
docs quote (docs/settling.md, "A valve whose gain is off the model's").
"""

import argparse
import dataclasses
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import controller_fmu.controller as controller  # noqa: E402
import controller_fmu.settling as settling  # noqa: E402
from controller_fmu.laws import Decision  # noqa: E402
from controller_fmu.parameters import settings_from_parameters  # noqa: E402
from cosim.host.inprocess import run_inprocess  # noqa: E402
from cosim.paper.disturbance import UNIFORM  # noqa: E402
from cosim.paper.metrics import rmse  # noqa: E402
from cosim.paper.scenarios import SCENARIOS  # noqa: E402
from plant_fmu.parameters import DEFAULT_PARAMETERS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "figures" / "settling_gain.png"
GAINS = np.round(np.arange(0.7, 1.61, 0.05), 2)


def case(key):
    return next(c for c in SCENARIOS["experiment"].cases if c.key == key)


def conventional_loop(gain, kalman=True):
    """The conventional law's linear closed loop over one 20 ms period.

    State ``[x_k, xh_{k-1}, u_{k-1}, u_{k-2}]``: the plant (its 20 ms delay is the
    design's one delay state), the filter's last estimate and the two commands in
    flight; ``u_k = -F [xh_k, u_{k-1}]`` unquantized and without the branch test, the
    plant's B times ``gain``.
    Without the filter the estimate is the measurement (K = I).
    """
    c = controller.MultirateController(settings_from_parameters(
        {**case("conventional").controller, "kalman": kalman}, 4))
    D = c.design
    A, B, F, I = D.A, D.B.reshape(-1), D.F.ravel(), np.eye(4)
    K = c.kalman_gain if kalman else I
    xh = np.zeros((4, 10))                      # xh_k = (I - K)(A xh_{k-1} + B u_{k-2}) + K x_k
    xh[:, 0:4], xh[:, 4:8], xh[:, 9] = K, (I - K) @ A, (I - K) @ B
    u = -F[:4] @ xh
    u[8] -= F[4]
    M = np.zeros((10, 10))
    M[0:4, 0:4], M[0:4, 8] = A, gain * B
    M[4:8], M[8], M[9, 8] = xh, u, 1.0
    return M


def sigma_response(gain, periods=12):
    """The conventional law's -F x_law after one period of 4 G+ pulses, per period."""
    key, log = "conventional", []
    c = case(key)
    plan = [1, 1, 1, 1]

    def scripted(self, U_law, y, delay, G_plus, G_minus):
        self.acting = len(log) == 1 and bool(plan)
        if not self.acting:
            return None
        out, plan[:] = plan[:self.design.slots], []
        return [G_plus if p > 0 else G_minus for p in out]

    law = controller.MultirateController._law

    def recording(self, x):
        d = law(self, x)
        dev = self.shield.deviation(gain - 1.0)
        log.append(float(-(self.design.F[0, :4] @ dev)) / (self.settings.G_plus / 2))
        return Decision(U=np.zeros(self.n), U_opt=d.U_opt, J=d.J, V=d.V, dV=d.dV, branch=False)

    saved = settling.Settler.decide, controller.MultirateController._law
    settling.Settler.decide, controller.MultirateController._law = scripted, recording
    try:
        schedule = dataclasses.replace(c.schedule, stop_time=(periods + 1) * 0.02)
        run_inprocess(schedule, {**c.plant, "sensor_noise": False, "impulse": 0.0},
                      {**c.controller, "settle": True})
    finally:
        settling.Settler.decide, controller.MultirateController._law = saved
    return np.array(log[1:])


def seed_run(settle, rules=True, seed=2, gain=1.3):
    """The experiment's conventional law, seed ``seed``'s drawn impulse, the plant's b_u x gain;
    ``rules=False``: the mode without the shield, the banked rest and the stand-down."""
    c = case("conventional")
    J, t = UNIFORM.draw(seed, DEFAULT_PARAMETERS["impulse"], DEFAULT_PARAMETERS["impulse_time"],
                        c.schedule.T_y)
    plant = {**c.plant, "seed": seed, "b_u": DEFAULT_PARAMETERS["b_u"] * gain, "impulse": J,
             "impulse_time": t}
    saved = (settling.Shield.explains, settling.outcome_surprises,
             controller.MultirateController.__init__)
    if not rules:
        init = controller.MultirateController.__init__

        def without_banking(self, *args, **kwargs):
            init(self, *args, **kwargs)
            self.settling_design = dataclasses.replace(
                self.settling_design, equilibrium=np.zeros_like(self.settling_design.equilibrium))

        settling.Shield.explains = lambda self, quiet, x, tolerance=0.0: False
        settling.outcome_surprises = lambda *args, **kwargs: False
        controller.MultirateController.__init__ = without_banking
    try:
        return run_inprocess(c.schedule, plant, {**c.controller, "settle": settle})
    finally:
        (settling.Shield.explains, settling.outcome_surprises,
         controller.MultirateController.__init__) = saved


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    radius = {k: [max(abs(np.linalg.eigvals(conventional_loop(g, k)))) for g in GAINS]
              for k in (True, False)}
    responses = {g: sigma_response(g) for g in (0.7, 1.0, 1.3)}
    runs = {"without the mode": seed_run(False), "the mode without the rules (before)":
            seed_run(True, rules=False), "the mode (shield, banked rest, stand-down)":
            seed_run(True)}

    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for kalman, style in ((True, "-o"), (False, "--s")):
        ax[0].plot(GAINS, radius[kalman], style, ms=3,
                   label="Kalman filter" if kalman else "no filter (x = y)")
    ax[0].axhline(1.0, color="black", lw=0.6)
    ax[0].set(xlabel="plant b_u / design b_u", ylabel="spectral radius per 20 ms",
              title="conventional law, linearized loop")
    ax[0].legend(fontsize=8)
    for g, r in responses.items():
        ax[1].plot(np.arange(1, len(r) + 1), r, "-o", ms=3, label=f"valve x {g:g}")
    ax[1].axhline(0.0, color="black", lw=0.6)
    ax[1].set(xlabel="decisions after the pulses", ylabel="law's sigma / (G/2)",
              title="4 G+ pulses (5 ms) in the law's view")
    ax[1].legend(fontsize=8)
    for label, r in runs.items():
        ax[2].plot(r["time"], r["z"] * 1e3, lw=0.9,
                   label=f"{label}: {rmse(r['time'], r['z']) * 1e6:.0f} um")
    ax[2].axvspan(2.0, 4.0, color="grey", alpha=0.12)
    ax[2].set(xlabel="time [s]", ylabel="z [mm]", title="cell 15 (b_u x 1.3), seed 2")
    ax[2].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)

    for kalman in (True, False):
        first = next((g for g, r in zip(GAINS, radius[kalman]) if r > 1.0), None)
        print(f"conventional law, {'Kalman filter' if kalman else 'no filter'}: spectral radius "
              + ", ".join(f"{g:g}: {r:.4f}" for g, r in zip(GAINS, radius[kalman])
                          if g in (0.7, 1.0, 1.2, 1.3))
              + f"; first above 1 at b_u x {first}")
    for g, r in responses.items():
        print(f"4 G+ pulses, valve x {g:g}: law's sigma / (G/2) peaks at {r[np.argmax(abs(r))]:+.3f}"
              f" ({np.argmax(abs(r)) + 1} decisions after)")
    for label, r in runs.items():
        print(f"seed 2, b_u x 1.3, {label}: RMSE (2-4 s) {rmse(r['time'], r['z']) * 1e6:.1f} um")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
