"""Each figure shows what it claims to: checked on constructed results (no FMU)."""

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from test_claims import (GOOD_C, GOOD_P, experiment, impulse, kalman_result, pulse_result,
                         single_rate)

from cosim.paper import figures
from cosim.paper.claims import evaluate
from cosim.paper.metrics import CONVERGENCE_BAND
from table_model.model import VALVE_FLOW_MINUS, VALVE_FLOW_PLUS

LEVELS_1E4 = {VALVE_FLOW_MINUS * 1e4, 0.0, VALVE_FLOW_PLUS * 1e4}


def built(res):
    """``{file name: {axes label: axes}}`` of a result's figures, with its metrics."""
    res.metrics = evaluate(res)
    figs = figures.build(res)
    out = {name: {ax.get_label(): ax for ax in fig.axes} for name, fig in figs}
    _OPEN.extend(fig for _, fig in figs)
    return out


_OPEN = []


@pytest.fixture(autouse=True)
def close_figures():
    yield
    for fig in _OPEN:
        plt.close(fig)
    _OPEN.clear()


def step_lines(ax):
    return [ln for ln in ax.get_lines() if ln.get_drawstyle() == "steps-post"]


def rms_um(z, t):
    m = (t >= 2.0 - 1e-9) & (t <= 4.0 + 1e-9)
    return math.sqrt(float(np.mean(z[m] ** 2))) * 1e6


def test_fig13_zoom_panel_and_one_valve_lane_per_method():
    res = impulse(p=(0.36, 1.4e-5), c=(0.535, 4.3e-5), e=(0.36, 1.5e-5))
    for run, switch in zip(res.runs, (1.0, 1.1, 1.2)):        # a G1+ pulse per method
        u = run.data["u"].copy()
        u[(run.data["time"] >= switch) & (run.data["time"] < switch + 0.02)] = VALVE_FLOW_PLUS
        u[(run.data["time"] >= 1.3) & (run.data["time"] < 1.305)] = VALVE_FLOW_MINUS
        run.data["u"] = u
    axes = built(res)["fig13_impulse.png"]
    assert set(axes) == {"z", "zoom", "valve proposed", "valve conventional", "valve exact"}
    assert axes["zoom"].get_xlim() == (2.0, 4.0)
    legend = [t.get_text() for t in axes["zoom"].get_legend().get_texts()]
    for run, text in zip(res.runs, legend):
        assert run.case.label in text
        assert f"RMSE {rms_um(run.data['z'], run.data['time']):.1f} um" in text
    assert "RMSE 14.0 um" in legend[0] and "RMSE 43.0 um" in legend[1]
    for run in res.runs:
        (line,) = step_lines(axes[f"valve {run.case.key}"])
        y = line.get_ydata()
        assert set(np.unique(y)) == LEVELS_1E4                  # the three valve levels
        assert np.array_equal(y, np.nan_to_num(run.data["u"][:-1]) * 1e4)
        ticks = [t.get_text() for t in axes[f"valve {run.case.key}"].get_yticklabels()]
        assert ticks == ["G1-", "0", "G1+"]
    # The lanes cover the valve activity: from before the impulse to past the last switch.
    lo, hi = axes["valve exact"].get_xlim()
    assert lo < 1.0 and 1.305 < hi <= 1.5


def test_fig06_07_zoom_on_the_pulse_marks_L():
    res = pulse_result()
    figs = built(res)
    assert list(figs) == ["fig06_pulse_5ms.png", "fig07_pulse_20ms.png"]
    for (name, axes), run in zip(figs.items(), res.runs):
        pulse = run.case.open_loop
        lo, hi = axes["zoom u"].get_xlim()
        assert hi - lo == pytest.approx(0.2) and lo < pulse.start < pulse.start + 0.02 < hi
        assert axes["zoom z"].get_xlim() == (lo, hi)
        assert axes["z"].get_xlim() == (0.0, run.data["time"][-1])
        texts = [t.get_text() for t in axes["zoom u"].texts]
        assert "L = 20 ms" in texts
        assert f"pulse {pulse.duration * 1e3:g} ms = {pulse.level * pulse.duration:.3g} kg" \
            in texts
        command, act = step_lines(axes["zoom u"])
        assert np.array_equal(command.get_ydata(), run.data["u"] * 1e4)
        assert np.array_equal(act.get_ydata(), run.data["u_act"] * 1e4)
        # The y labels stay inside the figure.
        fig = axes["z"].figure
        fig.canvas.draw()
        for ax in axes.values():
            box = ax.yaxis.label.get_window_extent()
            assert box.x0 >= 0 and box.y0 >= 0 and box.y1 <= fig.bbox.height
    # Same z scale in Fig. 6 and 7, so the factor 4 is seen.
    six, seven = figs["fig06_pulse_5ms.png"], figs["fig07_pulse_20ms.png"]
    assert six["z"].get_ylim() == seven["z"].get_ylim()


def test_fig08_09_discrete_command_and_residual_on_their_own_axes():
    res = single_rate(d5=(0.35, 2e-5), d20=(0.55, 4e-5))
    for run in res.runs:
        if "continuous" in run.case.key:                # a big continuous command, as sigma
            run.data["u"] = np.where(run.data["time"] > 1.0, 6.5e-3 * np.exp(
                -(run.data["time"] - 1.0) / 0.02), 0.0)
        else:
            u = np.zeros_like(run.data["time"])
            u[200:204], u[210:214] = VALVE_FLOW_PLUS, VALVE_FLOW_MINUS
            run.data["u"] = u
    figs = built(res)
    assert list(figs) == ["fig08_single_rate_5ms.png", "fig09_single_rate_20ms.png"]
    for (name, axes), period in zip(figs.items(), ("5ms", "20ms")):
        disc, cont = f"conventional_{period}_discrete", f"conventional_{period}_continuous"
        assert set(axes) == {"z", "zoom", f"valve {disc}", f"u {cont}"}
        assert axes["zoom"].get_xlim() == (2.0, 4.0)
        (line,) = step_lines(axes[f"valve {disc}"])
        assert set(np.unique(line.get_ydata())) == LEVELS_1E4
        # The discrete command's axis is not stretched by the continuous actuator's peak.
        assert axes[f"valve {disc}"].get_ylim()[1] < 1.5 * VALVE_FLOW_PLUS * 1e4
        peak = np.abs(next(r for r in res.runs if r.case.key == cont).data["u"][:-1]).max()
        assert axes[f"u {cont}"].get_ylim()[1] >= peak * 1e4 > 10 * VALVE_FLOW_PLUS * 1e4
        legend = " ".join(t.get_text() for t in axes["zoom"].get_legend().get_texts())
        offset = {"5ms": 20.0, "20ms": 40.0}[period]
        assert f"RMSE {offset:.1f} um (mean {offset:.1f}, std 0.0)" in legend
    # One residual scale for both periods: the larger 20 ms error shows as larger.
    assert figs["fig08_single_rate_5ms.png"]["zoom"].get_ylim() == \
        figs["fig09_single_rate_20ms.png"]["zoom"].get_ylim()
    assert figs["fig08_single_rate_5ms.png"]["zoom"].get_ylim()[1] > 40


def test_fig16_four_states():
    axes = built(kalman_result())["fig16_kalman.png"]
    assert set(axes) == {"z", "dz", "p_a", "p_b"}
    assert [ln.get_label() for ln in axes["p_a"].get_lines()] == \
        ["measured (every T_y)", "estimated (Kalman)", "true"]


def test_fig17_18_spread_of_the_runs_band_and_lanes():
    res = experiment(GOOD_P, GOOD_C)
    figs = built(res)
    assert list(figs) == ["fig17_experiment_proposed.png", "fig18_experiment_conventional.png",
                          "fig19_experiment_best.png"]
    for name, key in (("fig17_experiment_proposed.png", "proposed"),
                      ("fig18_experiment_conventional.png", "conventional")):
        axes, runs = figs[name], res.of_case(key)
        assert set(axes) == {"z", "zoom", "valve lanes"}
        zoom = axes["zoom"]
        # The band |z| < 1e-4 m, shaded in um.
        band = [p for p in zoom.patches if p.get_label().startswith("|z| < 1e-4 m")]
        assert len(band) == 1
        ys = band[0].get_transform().transform(band[0].get_path().vertices)[:, 1]
        lo, hi = zoom.transData.inverted().transform([[0, ys.min()], [0, ys.max()]])[:, 1]
        assert (lo, hi) == pytest.approx((-CONVERGENCE_BAND * 1e6, CONVERGENCE_BAND * 1e6))
        # The min-max envelope of the runs.
        (envelope,) = [c for c in zoom.collections if isinstance(c, PolyCollection)]
        z = np.array([r.data["z"] for r in runs]) * 1e6
        verts = envelope.get_paths()[0].vertices[:, 1]
        assert verts.max() == pytest.approx(z[:, 270:].max())
        assert verts.min() == pytest.approx(z[:, 270:].min())
        # One thin line per run and the median.
        assert len(zoom.get_lines()) >= len(runs) + 1
        # One lane per run; each lane steps between the valve levels around its run number.
        lanes = step_lines(axes["valve lanes"])
        assert len(lanes) == len(runs)
        for k, (line, run) in enumerate(zip(lanes, runs), start=1):
            levels = (line.get_ydata() - k) / figures.LANE_HEIGHT * VALVE_FLOW_PLUS
            assert np.allclose(levels, np.nan_to_num(run.data["u"][:-1]), atol=1e-12)
    never = figs["fig18_experiment_conventional.png"]["zoom"].get_title()
    assert "never settle in 8 of 10 runs" in never


def test_fig19_shows_the_best_run_of_each_method():
    res = experiment(GOOD_P, GOOD_C)
    axes = built(res)["fig19_experiment_best.png"]
    assert set(axes) == {"z", "zoom", "valve proposed", "valve conventional"}
    best = {"proposed": res.of_case("proposed")[9], "conventional": res.of_case("conventional")[8]}
    for key, run in best.items():
        (line,) = step_lines(axes[f"valve {key}"])
        assert np.array_equal(line.get_ydata(), np.nan_to_num(run.data["u"][:-1]) * 1e4)
    legend = [t.get_text() for t in axes["zoom"].get_legend().get_texts()]
    assert any("proposed run 10: RMSE 30.0 um, settles after 0.4 s" in t for t in legend)
    assert any("conventional run 9: RMSE 50.0 um, settles after 0.6 s" in t for t in legend)


def test_draw_writes_the_pngs(tmp_path):
    res = impulse()
    res.metrics = evaluate(res)
    paths = figures.draw(res, tmp_path)
    assert [p.name for p in paths] == ["fig13_impulse.png"]
    data = paths[0].read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig13_impulse.png"]  # no .part
    assert plt.get_fignums() == []                          # nothing left open
    (tmp_path / "again").mkdir()
    again = figures.draw(res, tmp_path / "again")
    assert again[0].read_bytes() == data                    # no timestamp: the same bytes


def test_build_refuses_an_unknown_scenario():
    res = impulse()
    res.scenario = type(res.scenario)("nope", "-", "-", res.scenario.cases)
    with pytest.raises(ValueError, match="scenario 'nope' has no figures"):
        figures.build(res)
