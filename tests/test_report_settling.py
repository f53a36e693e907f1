"""The report's settling-mode section on small synthetic studies and scenario results."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from cosim.paper.runner import write_csv
from cosim.layout import SETTLING, SETTLING_FIGURE
from cosim.report.settling import GOALS
from cosim.report.settling import section as settling_section
from cosim.layout import RUNS as RUNS_FILE
from cosim.studies.runs import write_runs
from cosim.studies.summary import summary_data

METHODS = ("proposed", "conventional")
UNIFORM = {"distribution": "uniform", "impulse_spread": 0.2, "impulse_window": None}


def study(name, cells, seeds, parameters):
    return SimpleNamespace(name=name, scenario="experiment", methods=METHODS,
                           parameters=parameters, cells=cells, seeds=list(seeds),
                           metrics=("rmse", "convergence_time", "settles", "switches",
                                    "tail_switches", "peak"),
                           engine="fmu", build="native", confidence=0.95, plant="linear",
                           disturbance=UNIFORM, subgrids=())


def row(cell, method, seed, rmse, settles=True, tail=0):
    return {"run_id": f"{cell}-{method}-{seed}", "cell": cell, "method": method, "seed": seed,
            "status": "ok", "message": "", "params": {}, "rmse": rmse,
            "convergence_time": 0.5 if settles else None, "settles": settles, "switches": 9,
            "tail_switches": tail, "peak": 1e-3}


def write_study(out, s, rows):
    folder = out / "studies" / s.name
    folder.mkdir(parents=True)
    data = summary_data(s, rows)
    (folder / "summary.json").write_text(json.dumps(data))
    write_runs(folder, rows)
    return rows


#: Per robustness cell and law, the mode's effect on the RMSE [um] (noise of 1 um per seed).
EFFECTS = {(0, "proposed"): -30.0, (0, "conventional"): -90.0, (1, "proposed"): -25.0,
           (1, "conventional"): +0.2, (2, "proposed"): +12.0, (2, "conventional"): -40.0}
ROB_CELLS = [{"plant.L": 0.02}, {"plant.L": 0.03}, {"plant.L": 0.04}]


@pytest.fixture
def out(tmp_path):
    rng = np.random.default_rng(3)
    seeds = range(1, 101)
    # the experiment: 100 seeds, fixed and drawn impulse
    cells = [{"disturbance": "fixed"}, {"disturbance": "uniform"}]
    off, on = [], []
    for c in range(2):
        for seed in seeds:
            # with the mode, the conventional law beats the proposed one at the drawn impulse
            for m, before, after in (("proposed", 50e-6, 12e-6),
                                     ("conventional", 120e-6, (45e-6, 6e-6)[c])):
                off.append(row(c, m, seed, before + 3e-6 * rng.normal(), tail=1))
                # one conventional run with the mode never settles
                on.append(row(c, m, seed, after + 2e-6 * rng.normal(),
                              settles=not (m == "conventional" and seed == 7)))
    write_study(tmp_path, study("disturbance", cells, seeds, ["disturbance"]), off)
    write_study(tmp_path, study("disturbance_settling", cells, seeds, ["disturbance"]), on)
    # the robustness grid: 3 cells, 20 seeds
    seeds = range(1, 21)
    off, on = [], []
    for c in range(3):
        for seed in seeds:
            for m in METHODS:
                base = 60e-6 + 10e-6 * rng.normal()
                off.append(row(c, m, seed, base))
                on.append(row(c, m, seed, base + (EFFECTS[(c, m)] + rng.normal()) * 1e-6))
    write_study(tmp_path, study("robustness_reduced", ROB_CELLS, seeds, ["plant.L"]), off)
    write_study(tmp_path, study("settling_reduced", ROB_CELLS, seeds, ["plant.L"]), on)
    return tmp_path


def scenario_metrics(settle, rmse):
    """Just what the section reads of the impulse and single-rate scenarios' metrics.json."""
    controller = {"settle": True} if settle else {}
    cases = {"conventional_20ms_continuous": {"not_applicable": ["controller.settle"]
                                              if settle else []}}
    impulse = {law: {"rmse": r, "convergence_time": 0.4, "tail_switches": 0}
               for law, r in rmse.items()}
    return {"impulse": {**impulse, "provenance": {"overrides": {"controller": controller}}},
            "single-rate": {"conventional_20ms_continuous": {"rmse": 2e-6, "convergence_time":
                                                             0.2, "tail_switches": 99},
                            "provenance": {"overrides": {"controller": controller},
                                           "cases": cases}}}


def section(out, metrics=None, settled=None):
    metrics = scenario_metrics(False, {"proposed": 14e-6, "conventional": 43e-6,
                                       "exact": 14e-6}) if metrics is None else metrics
    settled = scenario_metrics(True, {"proposed": 4e-6, "conventional": 14e-6,
                                      "exact": 5e-6}) if settled is None else settled
    return settling_section(out, metrics, settled)


def goal_lines(text):
    return [line for line in text.split("### The goals", 1)[1].split("###", 1)[0].splitlines()
            if line.startswith("| beyond the paper")]


def test_without_inputs_there_is_no_section_nor_in_the_report_of_the_mode_itself(tmp_path, out):
    assert settling_section(tmp_path / "empty", {}, {}) is None
    on = scenario_metrics(True, {"proposed": 1e-6})
    assert settling_section(out, on, {}) is None           # out/settling's own report


def test_the_goals_are_judged_from_the_runs(out):
    text = section(out)
    rows = goal_lines(text)
    on = json.loads((out / "studies" / "disturbance_settling" / "summary.json").read_text())
    for cell in on["cells"]:
        impulse = cell["params"]["disturbance"]
        for law, limit in GOALS["rmse"].items():
            mean = np.mean([r["rmse"] for r in json_rows(out, "disturbance_settling")
                            if r["cell"] == cell["cell"] and r["method"] == law])
            line = next(r for r in rows if f"{impulse} impulse: mean RMSE" in r and law in r)
            assert line.endswith("| holds |" if mean <= limit else "| does not hold |"), line
            assert f"{mean * 1e6:.3g}" in line
        settle = next(r for r in rows if f"every run settles ({impulse}" in r)
        assert "conventional 99 of 100" in settle and settle.endswith("| does not hold |")
    impulse = [r for r in rows if "noise-free Fig. 13" in r]
    # 4, 14, 5 um: the goal is the MPCs'; the conventional law is reported, not judged.
    assert [r.rsplit("|", 2)[1].strip() for r in impulse] == ["holds", "(reported)", "holds"]


def json_rows(out, name):
    from cosim.studies.runs import read_runs
    return read_runs(out / "studies" / name)


def brute_force_outcomes(out):
    off, on = json_rows(out, "robustness_reduced"), json_rows(out, "settling_reduced")
    level = 1 - 0.05 / len(EFFECTS)
    outcomes = {}
    for (c, m) in EFFECTS:
        a = [r["rmse"] for r in on if (r["cell"], r["method"]) == (c, m)]
        b = [r["rmse"] for r in off if (r["cell"], r["method"]) == (c, m)]
        ci = stats.ttest_rel(a, b).confidence_interval(level)
        outcomes[(c, m)] = "better" if ci.high < 0 else "worse" if ci.low > 0 else "undecided"
    return outcomes


def test_the_robustness_comparison_counts_the_adjusted_intervals(out):
    text = section(out)
    want = brute_force_outcomes(out)
    better = sum(v == "better" for v in want.values())
    worse = sum(v == "worse" for v in want.values())
    assert f"**better** beyond the interval in {better} of 6 (cell, law) pairs" in text
    assert f"**worse** in {worse}, undecided in {6 - better - worse}" in text
    # the worse and undecided pairs are listed by what their cell varies
    listed = [line for line in text.split("Where it is worse or undecided", 1)[1].splitlines()
              if line.startswith("- cell")]
    assert len(listed) == 6 - better
    for (c, m), v in want.items():
        if v != "better":
            assert any(line.startswith(f"- cell {c} (plant.L = {ROB_CELLS[c]['plant.L']:g}), "
                                       f"{m}: **{v}**") for line in listed), (c, m)
    rows = goal_lines(text)
    share = next(r for r in rows if "in a share of the (cell, law) pairs" in r)
    assert share.endswith("| holds |" if better / 6 >= 0.9 else "| does not hold |")
    never = next(r for r in rows if "never worse" in r)
    assert never.endswith("| holds |" if worse == 0 else "| does not hold |")
    assert worse == 1 and never.endswith("| does not hold |")       # cell 2, proposed


def test_the_experiment_table_pairs_each_law_with_itself(out):
    text = section(out)
    table = text.split("### The experiment over 100 seeds", 1)[1].split("###", 1)[0]
    lines = [line for line in table.splitlines() if line.startswith("| fixed")
             or line.startswith("| uniform")]
    assert [line.split(" | ")[1] for line in lines] == ["proposed", "conventional"] * 2
    off, on = json_rows(out, "disturbance"), json_rows(out, "disturbance_settling")
    a = [r["rmse"] for r in on if (r["cell"], r["method"]) == (0, "proposed")]
    b = [r["rmse"] for r in off if (r["cell"], r["method"]) == (0, "proposed")]
    ci = stats.ttest_rel(a, b).confidence_interval(1 - 0.05 / 4)
    d = np.mean(np.subtract(a, b))
    assert f"{d * 1e6:+.3g} [{ci.low * 1e6:.3g}, {ci.high * 1e6:.3g}] | better" in lines[0]
    assert "| 1 / 0 |" in lines[0]                         # tail switches without / with


def test_studies_that_are_not_twins_are_named_not_compared(out):
    folder = out / "studies" / "settling_reduced"
    data = json.loads((folder / "summary.json").read_text())
    data["cells"][1]["params"]["plant.L"] = 0.05
    (folder / "summary.json").write_text(json.dumps(data))
    (out / "studies" / "disturbance_settling" / RUNS_FILE).unlink()
    text = section(out)
    assert ("Not compared: `robustness_reduced` and `settling_reduced` are not twins: cell 1: "
            "the parameters differ (plant.L = 0.03 robustness_reduced, 0.05 "
            "settling_reduced)") in text
    assert f"`disturbance_settling/{RUNS_FILE}` is missing" in text
    assert "the robustness grid: better" not in text       # no verdict without a comparison


def test_the_scenarios_side_by_side_name_the_cases_the_mode_skips(out):
    text = section(out)
    table = text.split("### The closed-loop scenarios", 1)[1].split("###", 1)[0]
    line = next(x for x in table.splitlines() if "conventional_20ms_continuous" in x)
    assert "| 2 / 2 |" in line and "continuous actuator: runs without the mode" in line
    line = next(x for x in table.splitlines() if x.startswith("| impulse | conventional"))
    assert "| 43 / 14 |" in line
    assert "single-rate/conventional_20ms_continuous) without it" in table


def test_the_figure_is_drawn_from_both_impulse_runs(out):
    assert "No figure" in section(out)
    t = np.arange(0.0, 5.0001, 0.005)
    for folder, level in ((out / "impulse", 40e-6), (out / SETTLING / "impulse", 4e-6)):
        folder.mkdir(parents=True)
        for law in ("proposed", "conventional", "exact"):
            write_csv(folder / f"{law}.csv", {"time": t, "u": 0 * t, "z": level + 0 * t})
    text = section(out)
    assert f"![settling mode, Fig. 13]({SETTLING_FIGURE})" in text
    assert (out / SETTLING_FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def scipy_tab1(rows, cell):
    """Proposed - conventional over a cell's seeds: mean, 95 % t interval, Wilcoxon p."""
    by = {(r["method"], r["seed"]): r["rmse"] for r in rows if r["cell"] == cell}
    seeds = sorted({seed for _, seed in by})
    d = np.array([by[("proposed", s)] - by[("conventional", s)] for s in seeds])
    ci = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
    return d.mean(), ci.low, ci.high, stats.wilcoxon(d).pvalue


def holm_by_hand(p_values, signs, alpha=0.05):
    """Holm's step-down: "holds" (proposed smaller), "flips", or "not resolved"."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    rejected = set()
    for i, k in enumerate(order):
        if p_values[k] > alpha / (len(order) - i):
            break
        rejected.add(k)
    return ["not resolved" if k not in rejected else "holds" if signs[k] < 0 else "**flips**"
            for k in range(len(p_values))]


def test_tab1_with_the_mode_pits_the_laws_against_each_other_as_scipy_says(out):
    text = section(out)
    part = text.split("### Tab. 1, 2 with the mode", 1)[1]
    table = [line for line in part.splitlines() if line.startswith(("| fixed", "| uniform"))]
    assert [line.split(" | ")[0][2:] for line in table] == [
        "fixed, off", "uniform, off", "fixed, on", "uniform, on"]
    for name, rows_of_mode in (("disturbance", table[:2]), ("disturbance_settling", table[2:])):
        rows = json_rows(out, name)
        got = [scipy_tab1(rows, cell) for cell in (0, 1)]
        verdicts = holm_by_hand([g[3] for g in got], [g[0] for g in got])
        for (mean, low, high, p), verdict, line in zip(got, verdicts, rows_of_mode):
            cols = line.split(" | ")
            assert cols[3] == (f"{mean * 1e6:+.3g} [{low * 1e6:.3g}, {high * 1e6:.3g}] "
                               f"(p = {p:.2g})"), line
            assert cols[4] == verdict, line
            for law, col in (("proposed", 1), ("conventional", 2)):
                m = np.mean([r["rmse"] for r in rows if r["method"] == law
                             and r["cell"] == table.index(line) % 2])
                assert cols[col].startswith(f"{m * 1e6:.3g} ["), (law, line)
    # With the mode the conventional law wins at the drawn impulse, and the text says so.
    assert table[3].split(" | ")[4] == "**flips**" and table[2].split(" | ")[4] == "holds"
    words = next(line for line in part.splitlines() if line.startswith("- **uniform impulse**"))
    on = json_rows(out, "disturbance_settling")
    conv = np.mean([r["rmse"] for r in on if (r["cell"], r["method"]) == (1, "conventional")])
    prop = np.mean([r["rmse"] for r in on if (r["cell"], r["method"]) == (1, "proposed")])
    assert (f"the conventional law's mean RMSE is {conv * 1e6:.3g} um against the proposed "
            f"law's {prop * 1e6:.3g} um") in words
    assert "Tab. 1 **flips** (Holm: **flips**)" in words


def test_tab1_with_the_mode_over_the_grid_counts_the_cells_as_scipy_says(out):
    text = section(out)
    part = text.split("### Tab. 1, 2 with the mode", 1)[1]
    for mode, name in (("without", "robustness_reduced"), ("with", "settling_reduced")):
        rows = json_rows(out, name)
        got = [scipy_tab1(rows, cell) for cell in range(len(ROB_CELLS))]
        holds = sum(high < 0 for _, _, high, _ in got)
        flips = sum(low > 0 for _, low, _, _ in got)
        block = part.split(f"- {mode} the mode (`{name}`):", 1)[1].split("\n- ", 1)[0]
        assert (f"Tab. 1 (the proposed method has the smaller RMSE): holds in {holds} of 3 "
                f"cells, flips in {flips}") in block, (mode, block)
        kept = sum(v != "not resolved" for v in holm_by_hand([g[3] for g in got],
                                                            [g[0] for g in got]))
        assert f"{kept} of the {holds + flips} Tab. 1 verdicts of the t intervals survive" \
            in block, (mode, block)


def test_tab1_with_the_mode_says_which_study_is_missing(out):
    import shutil
    shutil.rmtree(out / "studies" / "disturbance_settling")
    text = section(out)
    part = text.split("### Tab. 1, 2 with the mode", 1)[1]
    assert ("Not judged for the experiment: no study `disturbance_settling` yet (`cosim sweep "
            "studies/disturbance_settling.toml --fmus native`).") in part
    assert "- with the mode (`settling_reduced`):" in part      # the grid is still judged
