"""summary.md, summary.json, the study figures and the report's Robustness section.

Checked on constructed result rows of a real :class:`cosim.studies.study.Study` (and a
small study-like dataclass for grids without declared sub-grids); every
expected interval and verdict is computed here with scipy.stats from the rows.
"""

import json
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from scipy import stats

from cosim.report import write_report
from cosim.report.robustness import section as robustness_section
from cosim.studies import figures as study_figures
from cosim.studies.study_file import study_from_dict
from cosim.studies.cell_stats import summarize
from cosim.studies.summary import subgrids, write_summary

METHODS = ("proposed", "conventional")
#: Effect of the proposed method on the RMSE per cell [um] (negative: it is better).
EFFECT = {(-1e6, 0.02, 1.0): +5.0, (-1.5e5, 0.02, 1.0): -5.0, (0.0, 0.02, 1.0): 0.0,
          (-1.5e5, 0.015, 0.5): -5.0, (-1.5e5, 0.015, 2.0): +5.0, (-1.5e5, 0.025, 0.5): 0.0,
          (-1.5e5, 0.025, 2.0): -5.0}
FAILED = {(1, "conventional", 4): "plant: L = 0.02 refused"}


def make_study(seeds=12):
    return study_from_dict({
        "name": "robust", "scenario": "experiment", "methods": list(METHODS), "seeds": seeds,
        "engine": "inprocess",
        "grid": [{"controller.dV_threshold": [-1e6, -1.5e5, 0.0]},
                 {"plant.L": [0.015, 0.025], "plant.noise_scale": [0.5, 2.0]}]})


def key(params):
    return (params["controller.dV_threshold"], params["plant.L"], params["plant.noise_scale"])


def make_rows(study):
    """Rows with a large seed-to-seed spread shared by both methods and a per-cell effect."""
    rng = np.random.default_rng(11)
    common = {s: rng.normal() for s in study.seeds}
    rows = []
    for c, params in enumerate(study.cells):
        for seed in study.seeds:
            conv = (40 + 15 * common[seed]) * 1e-6
            prop = conv + (EFFECT[key(params)] + rng.normal()) * 1e-6
            for method, rmse, p_settle in (("proposed", prop, 0.9), ("conventional", conv, 0.3)):
                message = FAILED.get((c, method, seed))
                settles = rng.random() < p_settle
                ok = message is None
                rows.append({
                    "run_id": f"{c}-{method}-{seed}", "study": study.name, "cell": c,
                    "params": dict(params), "method": method, "seed": seed,
                    "engine": "inprocess", "build": None, "plant_guid": None,
                    "controller_guid": None, "status": "ok" if ok else "failed",
                    "message": message or "", "rmse": rmse if ok else None,
                    "convergence_time": (0.4 + 0.1 * rng.random() if settles else None)
                    if ok else None, "settles": settles if ok else None,
                    "switches": int(rng.integers(5, 40)) if ok else None,
                    "peak": float(1e-3 + 1e-4 * rng.random()) if ok else None,
                    "wall_s": 0.1, "worker": "w"})
    return rows


def values(rows, cell, method, metric):
    return {r["seed"]: r[metric] for r in rows if r["cell"] == cell and r["method"] == method
            and r["status"] == "ok"}


def expected_rmse_difference(rows, cell):
    """scipy's paired t interval of proposed - conventional RMSE over the shared seeds."""
    p, c = values(rows, cell, "proposed", "rmse"), values(rows, cell, "conventional", "rmse")
    seeds = sorted(p.keys() & c.keys())
    a, b = np.array([p[s] for s in seeds]), np.array([c[s] for s in seeds])
    ci = stats.ttest_rel(a, b).confidence_interval(0.95)
    return float(np.mean(a - b)), ci.low, ci.high


def expected_verdict(rows, cell):
    _, low, high = expected_rmse_difference(rows, cell)
    return "better" if high < 0 else "worse" if low > 0 else "neither"


class Capture:
    """The figures write_summary saves, by file name (kept open until :meth:`close`)."""

    def __init__(self, monkeypatch):
        self.figs = {}
        real_save = study_figures.save

        def save(fig, folder, name):
            self.figs[name] = fig
            return real_save(fig, folder, name)
        monkeypatch.setattr(study_figures, "save", save)

    def close(self):
        for fig in self.figs.values():
            plt.close(fig)


@pytest.fixture
def captured(monkeypatch):
    """The figures write_summary saves, by file name (kept open until the test ends)."""
    capture = Capture(monkeypatch)
    yield capture.figs
    capture.close()


def write_once(folder, study, rows):
    """write_summary of ``study`` once for a module's tests (they only read what it wrote)."""
    with pytest.MonkeyPatch.context() as monkeypatch:
        capture = Capture(monkeypatch)
        path = write_summary(study, rows, folder)
    return capture, folder, path


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    study = make_study()
    rows = make_rows(study)
    folder = tmp_path_factory.mktemp("out") / "studies" / study.name
    capture, folder, path = write_once(folder, study, rows)
    yield study, rows, folder, path, capture.figs
    capture.close()


def test_summary_md_says_how_many_verdicts_survive_holm(written):
    _, rows, folder, path, _ = written
    text = path.read_text()
    # Independently: scipy's Wilcoxon p per cell, Holm's loop, the t verdicts from scipy.
    p = []
    for cell in range(7):
        a, b = values(rows, cell, "proposed", "rmse"), values(rows, cell, "conventional", "rmse")
        seeds = sorted(a.keys() & b.keys())
        p.append(stats.wilcoxon([a[s] - b[s] for s in seeds]).pvalue)
    order = sorted(range(7), key=p.__getitem__)
    survive = set()
    for i, k in enumerate(order):
        if p[k] > 0.05 / (7 - i):
            break
        survive.add(k)
    raw = {c: expected_verdict(rows, c) for c in range(7)}
    judged = [c for c, v in raw.items() if v != "neither"]
    kept = [c for c in judged if c in survive]
    assert 0 < len(kept) <= len(judged)
    assert (f"Holm over the Wilcoxon p values of the 7 tested cells, family-wise 5%): "
            f"{len(kept)} of the {len(judged)} RMSE verdicts of the t intervals survive") in text
    data = json.loads((folder / "summary.json").read_text())
    for c in data["cells"]:
        word = raw[c["cell"]] if c["cell"] in survive else "neither"
        assert c["adjusted"]["verdict"] == word
        line = next(ln for ln in text.splitlines()
                    if ln.startswith(f"| {c['cell']} |") and "paired" in ln)
        assert f"| **{word}** (p = " in line


@pytest.mark.slow
def test_files_are_written_and_summary_json_is_study_stats(written):
    study, rows, folder, path, _ = written
    assert path == folder / "summary.md"
    data = json.loads((folder / "summary.json").read_text())
    names = sorted(p.name for p in folder.iterdir())
    # no .part left; runs.csv: the rows the summary was made from
    assert names == sorted(["summary.md", "summary.json", "runs.csv", *data["figures"]])
    assert len(data["figures"]) == 2                 # one line figure, one verdict map
    for name in data["figures"]:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    expected = summarize(rows, list(study.methods), study.metrics, study.confidence,
                         cells=[dict(c) for c in study.cells])
    got = [{k: v for k, v in c.items() if k != "conclusions"} for c in data["cells"]]
    assert got == json.loads(json.dumps(expected))
    assert data["study"]["seeds"] == {"count": 12, "first": 1, "last": 12}
    assert data["runs"] == {"total": len(rows), "ok": len(rows) - 1, "failed": 1}
    # Independently of study_stats: scipy on the raw rows.
    for cell in data["cells"]:
        mean, low, high = expected_rmse_difference(rows, cell["cell"])
        d = cell["difference"]["rmse"]
        assert (d["mean"], d["ci_low"], d["ci_high"]) == pytest.approx((mean, low, high),
                                                                       rel=1e-9)
        assert cell["verdict"] == expected_verdict(rows, cell["cell"])
        k = sum(bool(v) for v in values(rows, cell["cell"], "proposed", "settles").values())
        n = len(values(rows, cell["cell"], "proposed", "settles"))
        ci = stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
        share = cell["methods"]["proposed"]["metrics"]["settles"]
        assert (share["mean"], share["ci_low"], share["ci_high"]) == pytest.approx(
            (k / n, ci.low, ci.high), abs=1e-12)
    assert data["cells"][1]["methods"]["conventional"]["failed"] == 1
    assert data["cells"][1]["methods"]["conventional"]["failure_messages"] == {
        "plant: L = 0.02 refused": 1}
    assert data["cells"][1]["difference"]["rmse"]["n"] == 11
    # The study's sub-grids, the base cell (cell 1) in the first one.
    subs = [(s["parameters"], s["cells"]) for s in data["subgrids"]]
    assert subs == [(["controller.dV_threshold"], [0, 1, 2]),
                    (["plant.L", "plant.noise_scale"], [3, 4, 5, 6])]


@pytest.mark.slow
def test_line_figure_shows_means_bands_and_the_paired_difference(written):
    study, rows, folder, _, figs = written
    fig = figs["subgrid01_controller.dV_threshold.png"]
    axes = {ax.get_label(): ax for ax in fig.axes if ax.get_visible()}
    assert set(axes) == {*study.metrics, "difference rmse"}      # the grid's spare panel hidden
    ax = axes["rmse"]
    assert ax.get_xlabel() == "controller.dV_threshold [-]"
    assert "[um]" in ax.get_ylabel()
    cells = [0, 1, 2]                                  # thresholds -1e6, -1.5e5, 0
    for method, line in zip(METHODS, ax.get_lines()):
        assert line.get_label() == method
        assert list(line.get_xdata()) == [-1e6, -1.5e5, 0.0]
        means = [np.mean(list(values(rows, c, method, "rmse").values())) * 1e6 for c in cells]
        assert line.get_ydata() == pytest.approx(means, rel=1e-12)
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2
    # Each method's band spans scipy's t interval at every threshold.
    for method, band in zip(METHODS, bands):
        verts = band.get_paths()[0].vertices
        for c, threshold in zip(cells, (-1e6, -1.5e5, 0.0)):
            x = list(values(rows, c, method, "rmse").values())
            low, high = stats.t.interval(0.95, len(x) - 1, loc=np.mean(x), scale=stats.sem(x))
            at = verts[np.isclose(verts[:, 0], threshold)][:, 1]
            for bound in (low * 1e6, high * 1e6):
                assert np.isclose(at, bound, rtol=1e-9).any()
    # The difference panel: the zero line and the paired means, in um.
    diff = axes["difference rmse"]
    zero = [ln for ln in diff.get_lines() if ln.get_label() == "no difference"]
    assert len(zero) == 1 and list(zero[0].get_ydata()) == [0, 0]
    (mean_line,) = [ln for ln in diff.get_lines() if ln.get_label() != "no difference"]
    assert mean_line.get_ydata() == pytest.approx(
        [expected_rmse_difference(rows, c)[0] * 1e6 for c in cells], rel=1e-9)
    assert axes["settles"].get_ylabel() == "share of runs that settle [-]"
    assert axes["peak"].get_ylabel() == "peak |z| [mm]"


@pytest.mark.slow
def test_verdict_map_colours_each_cell_by_its_verdict(written):
    _, rows, _, _, figs = written
    fig = figs["subgrid02_plant.L_plant.noise_scale.png"]
    (ax,) = [a for a in fig.axes if a.get_label() == "verdict map"]
    assert ax.get_xlabel() == "plant.L [s]" and ax.get_ylabel() == "plant.noise_scale [-]"
    (image,) = ax.get_images()
    grid = np.asarray(image.get_array())
    assert grid.shape == (2, 2)                        # rows: noise 0.5, 2; columns: L
    at = {(0.015, 0.5): 3, (0.015, 2.0): 4, (0.025, 0.5): 5, (0.025, 2.0): 6}
    for (L, scale), cell in at.items():
        i, j = (0.015, 0.025).index(L), (0.5, 2.0).index(scale)
        code = study_figures.VERDICT_CODES[expected_verdict(rows, cell)]
        assert grid[j, i] == code
    assert {expected_verdict(rows, c) for c in at.values()} >= {"better", "worse"}
    texts = {t.get_text() for t in ax.texts}
    assert f"{expected_rmse_difference(rows, 4)[0] * 1e6:+.2g}" in texts


@pytest.mark.slow
def test_summary_md_has_a_table_per_subgrid_and_says_where_it_wins(written):
    _, rows, _, path, _ = written
    text = path.read_text()
    assert text.count("## Sub-grid ") == 2
    assert "| cell | `controller.dV_threshold` | method |" in text
    assert "| cell | `plant.L` | `plant.noise_scale` | method |" in text
    verdicts = {c: expected_verdict(rows, c) for c in range(7)}
    for cell, word in verdicts.items():
        line = next(ln for ln in text.splitlines()
                    if ln.startswith(f"| {cell} |") and "paired" in ln)
        assert f"**{word}**" in line
    # The paired interval of the worse threshold, as scipy gives it, in um.
    mean, low, high = expected_rmse_difference(rows, 0)
    assert f"{mean * 1e6:+.3g} [{low * 1e6:.3g}, {high * 1e6:.3g}]" in text
    words = text.split("## Intervals")[0]
    better = [c for c, v in verdicts.items() if v == "better"]
    worse = [c for c, v in verdicts.items() if v == "worse"]
    assert f"conventional one, beyond the 95% paired interval, in {len(better)}; a larger " \
           f"one in {len(worse)}" in words
    assert "along `controller.dV_threshold`" in words
    assert "smaller RMSE at -150000" in words and "larger RMSE at -1e+06" in words
    # The failed run: counted in its cell's rows.
    base = [ln for ln in text.splitlines() if ln.startswith("| 1 | -150000 | conventional")]
    assert base[0].endswith("| 1 |") and "| 11 |" in base[0]


@pytest.mark.slow
def test_a_study_with_one_seed_says_there_is_no_interval(tmp_path, captured):
    study = make_study(seeds=1)
    rows = make_rows(study)
    rows = [r for r in rows if (r["cell"], r["method"], r["seed"]) not in FAILED]
    path = write_summary(study, rows, tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text())
    for cell in data["cells"]:
        assert cell["verdict"] == "neither"
        assert cell["methods"]["proposed"]["metrics"]["rmse"]["ci_low"] is None
    assert "(no interval)" in path.read_text()
    assert "have too few runs for an interval" in path.read_text()
    fig = captured["subgrid01_controller.dV_threshold.png"]
    rmse = next(a for a in fig.axes if a.get_label() == "rmse")
    assert not [c for c in rmse.collections if isinstance(c, PolyCollection)]   # no bands


@dataclass(frozen=True)
class LooseStudy:
    """A study-like object without declared sub-grids: write_summary infers them."""
    name: str
    scenario: str
    methods: tuple
    parameters: tuple
    cells: tuple
    seeds: tuple
    metrics: tuple = ("rmse", "settles")
    engine: str = "inprocess"
    build: object = None
    confidence: float = 0.9


def test_subgrids_are_inferred_from_the_cells():
    # Each one-parameter line names only its own parameter.
    own = [{"plant.L": 0.015}, {"plant.L": 0.025}, {"plant.b_u": 1.0}, {"plant.b_u": 2.0}]
    assert [(s["parameters"], s["cells"]) for s in subgrids(own)] == [
        (["plant.L"], [0, 1]), (["plant.b_u"], [2, 3])]
    # One-at-a-time lines through a baseline, every cell naming every parameter.
    full = [{"a": 1, "b": 10}, {"a": 2, "b": 10}, {"a": 0, "b": 10}, {"a": 1, "b": 20},
            {"a": 1, "b": 30}]
    subs = subgrids(full, ("a", "b"))
    assert [(s["parameters"], s["cells"], s["fixed"]) for s in subs] == [
        (["a"], [2, 0, 1], {"b": 10}), (["b"], [0, 3, 4], {"a": 1})]
    # A full product is one two-parameter grid.
    product = [{"a": a, "b": b} for a in (1, 2) for b in (5, 6, 7)]
    (sub,) = subgrids(product, ("a", "b"))
    assert sub["parameters"] == ["a", "b"] and sub["product"] and len(sub["cells"]) == 6


@pytest.mark.slow
def test_write_summary_with_a_study_like_object(tmp_path, captured):
    cells = ({"plant.L": 0.015}, {"plant.L": 0.02}, {"plant.L": 0.025})
    study = LooseStudy("loose", "experiment", METHODS, ("plant.L",), cells, tuple(range(8)))
    rows = []
    for c, params in enumerate(cells):
        for s in study.seeds:
            for m, shift in (("proposed", -3 + 3 * c), ("conventional", 0)):
                rows.append({"run_id": f"{c}{m}{s}", "cell": c, "params": params, "method": m,
                             "seed": s, "status": "ok", "message": "",
                             "rmse": (30 + s + shift + 0.1 * (s % 3)) * 1e-6,
                             "convergence_time": 0.5, "settles": True, "switches": 3,
                             "peak": 1e-3})
    write_summary(study, rows, tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [c["verdict"] for c in data["cells"]] == ["better", "neither", "worse"]
    assert data["study"]["confidence"] == 0.9
    d = data["cells"][0]["difference"]["rmse"]
    diffs = [(-3 + 0.0) * 1e-6] * 8                   # the same shift on every seed
    assert d["mean"] == pytest.approx(np.mean(diffs), rel=1e-6)
    fig = captured["subgrid01_plant.L.png"]
    assert {a.get_label() for a in fig.axes} >= {"rmse", "settles", "difference rmse"}
    assert next(a for a in fig.axes if a.get_label() == "rmse").get_xlabel() == "plant.L [s]"


@pytest.mark.slow
def test_report_robustness_section_says_where_the_conclusions_hold_and_flip(written, tmp_path):
    _, rows, folder, _, _ = written
    out = folder.parent.parent
    section = robustness_section(out)
    assert section.startswith("## Robustness")
    verdicts = {c: expected_verdict(rows, c) for c in range(7)}
    holds = sum(v == "better" for v in verdicts.values())
    flips = [c for c, v in verdicts.items() if v == "worse"]
    assert f"holds in {holds} of 7 cells, flips in {len(flips)} (" in section
    assert "controller.dV_threshold = -1e+06" in section.split("Tab. 2")[0]
    for cell, v in verdicts.items():
        line = next(ln for ln in section.splitlines() if ln.startswith(f"| {cell} |"))
        mean, low, high = expected_rmse_difference(rows, cell)
        assert f"{mean * 1e6:+.3g} [{low * 1e6:.3g}, {high * 1e6:.3g}]" in line
        assert {"better": "| holds |", "worse": "| **flips** |",
                "neither": "| not resolved |"}[v] in line
    # Holm beside it, from summary.json's adjusted verdicts (checked against a hand loop in
    # test_summary_md_says_how_many_verdicts_survive_holm).
    data = json.loads((out / "studies" / "robust" / "summary.json").read_text())
    kept = 0
    for c in data["cells"]:
        line = next(ln for ln in section.splitlines() if ln.startswith(f"| {c['cell']} |"))
        word = {"better": "holds", "worse": "**flips**", "neither": "not resolved"}[
            c["adjusted"]["verdict"]]
        assert line.split(" | ")[4].startswith(word)
        kept += c["adjusted"]["verdict"] == c["verdict"] != "neither"
    judged = sum(v != "neither" for v in verdicts.values())
    assert f"{kept} of the {judged} Tab. 1 verdicts of the t intervals survive" in section
    assert "studies/robust/summary.md" in section
    report = write_report(out).read_text()
    assert "## Robustness" in report and "### Study `robust`" in report
    # A broken summary is named, not fatal; no studies, no section.
    bad = out / "studies" / "broken"
    bad.mkdir()
    (bad / "summary.json").write_text("{not json")
    assert "`studies/broken/summary.json` cannot be read" in robustness_section(out)
    assert robustness_section(tmp_path / "empty") is None


# -- a categorical axis: the plant model ---------------------------------------------------------

B_U = 2.71795e9
#: Effect of the proposed method on the RMSE [um] per (b_u factor, plant model, sensor noise).
PLANT_EFFECT = {(0.8, "linear", True): -5.0, (1.0, "linear", True): -5.0,
                (1.0, "nonlinear", True): +5.0, (1.0, "linear", False): -5.0,
                (1.0, "nonlinear", False): 0.0}


def plant_study(seeds=12):
    return study_from_dict({
        "name": "plants", "scenario": "experiment", "methods": list(METHODS), "seeds": seeds,
        "engine": "inprocess",
        "grid": [{"plant.b_u": {"scale": [0.8, 1.0]}},
                 {"plant": ["linear", "nonlinear"]},
                 {"plant": ["linear", "nonlinear"], "plant.sensor_noise": [False, True]}]})


def plant_rows(study):
    """Rows as make_rows gives them, with the effects of PLANT_EFFECT."""
    rng = np.random.default_rng(5)
    common = {s: rng.normal() for s in study.seeds}
    rows = []
    for c, params in enumerate(study.cells):
        effect = PLANT_EFFECT[(round(params["plant.b_u"] / B_U, 6), params["plant"],
                               params["plant.sensor_noise"])]
        for seed in study.seeds:
            conv = (40 + 15 * common[seed]) * 1e-6
            prop = conv + (effect + rng.normal()) * 1e-6
            for method, rmse in (("proposed", prop), ("conventional", conv)):
                rows.append({"run_id": f"{c}-{method}-{seed}", "study": study.name, "cell": c,
                             "params": dict(params), "method": method, "seed": seed,
                             "engine": "inprocess", "build": None, "plant_guid": None,
                             "controller_guid": None, "status": "ok", "message": "",
                             "rmse": rmse, "convergence_time": 0.5, "settles": True,
                             "switches": 10, "peak": 1e-3, "wall_s": 0.1, "worker": "w"})
    return rows


@pytest.fixture(scope="module")
def plants_written(tmp_path_factory):
    study = plant_study()
    assert study.cells[0]["plant.b_u"] == pytest.approx(0.8 * B_U)   # the base b_u is B_U
    rows = plant_rows(study)
    capture, folder, path = write_once(tmp_path_factory.mktemp("plants"), study, rows)
    yield study, rows, folder, path, capture.figs
    capture.close()


@pytest.mark.slow
def test_a_plant_axis_is_a_column_and_a_study_key_in_the_summary(plants_written):
    study, rows, folder, path, _ = plants_written
    data = json.loads((folder / "summary.json").read_text())
    assert data["study"]["plant"] == "linear"
    assert data["study"]["plant_models"] == ["linear", "nonlinear"]
    assert data["study"]["parameters"] == ["plant.b_u", "plant", "plant.sensor_noise"]
    assert [c["params"]["plant"] for c in data["cells"]] == [c["plant"] for c in study.cells]
    assert [c["verdict"] for c in data["cells"]] == [expected_verdict(rows, c)
                                                     for c in range(len(study.cells))]
    assert {expected_verdict(rows, c) for c in range(5)} == {"better", "worse", "neither"}
    text = path.read_text()
    assert "plant models linear, nonlinear (the `plant` axis)" in text
    assert "| cell | `plant` | method |" in text
    assert "| cell | `plant` | `plant.sensor_noise` | method |" in text
    for cell, params in enumerate(study.cells):
        if params["plant.b_u"] != B_U:
            continue
        line = next(ln for ln in text.splitlines() if ln.startswith(
            f"| {cell} | {params['plant']} | {params['plant.sensor_noise']} |") and "paired" in ln)
        mean, low, high = expected_rmse_difference(rows, cell)
        assert f"{mean * 1e6:+.3g} [{low * 1e6:.3g}, {high * 1e6:.3g}]" in line
        assert f"**{expected_verdict(rows, cell)}**" in line
    words = text.split("## Intervals")[0]
    # cell 1 (linear) is better, cell 2 (nonlinear) worse, with the sensor noise on
    assert "- along `plant` (fixed: plant.b_u = 2.71795e+09 (linear plant only), " \
           "plant.sensor_noise = True): smaller RMSE at linear; larger RMSE at nonlinear." in words
    assert "- along `plant.b_u` (fixed: plant = linear, plant.sensor_noise = True)" in words


@pytest.mark.slow
def test_the_plant_axis_figure_has_its_models_as_categories(plants_written):
    study, rows, _, _, figs = plants_written
    fig = figs["subgrid02_plant.png"]
    axes = {ax.get_label(): ax for ax in fig.axes}
    ax = axes["rmse"]
    assert ax.get_xlabel() == "plant model"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["linear", "nonlinear"]
    cells = [1, 2]                                   # linear, nonlinear at the base settings
    for j, method in enumerate(METHODS):
        (points,) = [ln for ln in ax.get_lines() if ln.get_label() == method]
        assert points.get_linestyle() == "None"      # no line between two plant models
        offset = study_figures._DODGE * (j - 0.5)
        assert list(points.get_xdata()) == pytest.approx([0 + offset, 1 + offset])
        means = [np.mean(list(values(rows, c, method, "rmse").values())) * 1e6 for c in cells]
        assert points.get_ydata() == pytest.approx(means, rel=1e-12)
        (bars,) = [b for b in ax.collections if b.get_label() == f"_{method} interval"]
        for c, segment in zip(cells, bars.get_segments()):
            x = list(values(rows, c, method, "rmse").values())
            low, high = stats.t.interval(0.95, len(x) - 1, loc=np.mean(x), scale=stats.sem(x))
            assert sorted(segment[:, 1]) == pytest.approx([low * 1e6, high * 1e6], rel=1e-9)
    diff = axes["difference rmse"]
    (mean_points,) = [ln for ln in diff.get_lines() if ln.get_label() != "no difference"]
    assert list(mean_points.get_xdata()) == [0.0, 1.0]
    assert mean_points.get_ydata() == pytest.approx(
        [expected_rmse_difference(rows, c)[0] * 1e6 for c in cells], rel=1e-9)


@pytest.mark.slow
def test_the_plant_by_noise_verdict_map(plants_written):
    study, rows, _, _, figs = plants_written
    fig = figs["subgrid03_plant_plant.sensor_noise.png"]
    (ax,) = [a for a in fig.axes if a.get_label() == "verdict map"]
    assert ax.get_xlabel() == "plant model"
    xs = [t.get_text() for t in ax.get_xticklabels()]
    ys = [t.get_text() for t in ax.get_yticklabels()]
    assert sorted(xs) == ["linear", "nonlinear"] and sorted(ys) == ["False", "True"]
    grid = np.asarray(ax.get_images()[0].get_array())
    for cell, params in enumerate(study.cells):
        if params["plant.b_u"] != B_U:
            continue
        i, j = xs.index(params["plant"]), ys.index(str(params["plant.sensor_noise"]))
        assert grid[j, i] == study_figures.VERDICT_CODES[expected_verdict(rows, cell)]


@pytest.mark.slow
def test_a_sub_grid_with_one_plant_model_is_a_line_against_its_other_axis(tmp_path, captured):
    # plant = ["nonlinear"] is one value: the figure is drawn against plant.tau_v, the plant
    # named among the fixed parameters.
    study = study_from_dict({
        "name": "lag", "scenario": "experiment", "methods": list(METHODS), "seeds": 4,
        "engine": "inprocess",
        "grid": [{"plant": ["linear", "nonlinear"]},
                 {"plant": ["nonlinear"], "plant.tau_v": [0.0, 0.001, 0.004]}]})
    rows = []
    for c, params in enumerate(study.cells):
        for seed in study.seeds:
            for method, rmse in (("proposed", 30e-6 + c * 1e-6 + seed * 1e-7),
                                 ("conventional", 40e-6 + seed * 1e-7)):
                rows.append({"run_id": f"{c}-{method}-{seed}", "study": study.name, "cell": c,
                             "params": dict(params), "method": method, "seed": seed,
                             "engine": "inprocess", "build": None, "plant_guid": None,
                             "controller_guid": None, "status": "ok", "message": "",
                             "rmse": rmse, "convergence_time": 0.5, "settles": True,
                             "switches": 10, "peak": 1e-3, "wall_s": 0.1, "worker": "w"})
    write_summary(study, rows, tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["subgrids"][1]["figure"] == "subgrid02_plant_plant.tau_v.png"
    fig = captured["subgrid02_plant_plant.tau_v.png"]
    ax = {a.get_label(): a for a in fig.axes}["rmse"]
    assert ax.get_xlabel().startswith("plant.tau_v")
    (proposed,) = [ln for ln in ax.get_lines() if ln.get_label() == "proposed"]
    assert list(proposed.get_xdata()) == pytest.approx([0.0, 0.001, 0.004])
    cells = data["subgrids"][1]["cells"]
    expected = [np.mean([r["rmse"] for r in rows if r["cell"] == c and r["method"] == "proposed"])
                for c in cells]
    assert list(proposed.get_ydata()) == pytest.approx(np.array(expected) * 1e6)
    assert "plant = nonlinear" in fig._suptitle.get_text()


def test_runs_csv_holds_exactly_the_rows_of_the_summary(written):
    from cosim.layout import RUNS as RUNS_FILE
    from cosim.studies.runs import COLUMNS, read_runs
    _, rows, folder, _, _ = written
    back = read_runs(folder)
    assert len(back) == len(rows)
    for got, row in zip(back, rows):
        # every value as the row had it: floats exactly, None for a failed run's metrics
        # and for the metric these rows lack (tail_switches)
        assert got == {c: row.get(c) for c in COLUMNS}
    assert any(r["status"] == "failed" and r["rmse"] is None for r in back)
    assert any(r["convergence_time"] is None for r in back if r["status"] == "ok")
    lines = (folder / RUNS_FILE).read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS) and len(lines) == len(rows) + 1


def test_a_runs_csv_of_other_columns_is_refused_by_name(tmp_path):
    from cosim.layout import RUNS as RUNS_FILE
    from cosim.studies.runs import read_runs
    (tmp_path / RUNS_FILE).write_text("run_id,cell,method,seed,status,rmse\n")
    with pytest.raises(ValueError, match="columns run_id, cell, method, seed, status, rmse; "
                                         "expected .*tail_switches"):
        read_runs(tmp_path)


@pytest.mark.slow
def test_figures_drawn_in_forked_processes_are_the_files_drawn_here(tmp_path, monkeypatch):
    # From summary.PARALLEL_FIGURES figures on (robustness.toml has 12), write_summary draws
    # them in processes forked from this one: the same bytes as drawn one after the other.
    from cosim.studies import summary
    study = make_study()
    rows = make_rows(study)
    files = {}
    for label, threshold in (("forked", 2), ("here", 10 ** 9)):
        monkeypatch.setattr(summary, "PARALLEL_FIGURES", threshold)
        folder = tmp_path / label
        write_summary(study, rows, folder)
        files[label] = {p.name: p.read_bytes() for p in sorted(folder.iterdir())}
    assert files["forked"] == files["here"]
    assert len([n for n in files["here"] if n.endswith(".png")]) == 2


def test_without_figures_the_summary_has_the_same_numbers_and_no_png(written, tmp_path):
    # `cosim sweep --no-figures`: summary.json as with figures, but for the figure names;
    # no PNG written, and summary.md says so once instead of naming any
    study, rows, folder, _, _ = written
    bare = tmp_path / "bare"
    path = write_summary(study, rows, bare, figures=False)
    drawn = json.loads((folder / "summary.json").read_text())
    plain = json.loads((bare / "summary.json").read_text())
    assert drawn["figures"] and plain["figures"] == []
    assert [s["figure"] for s in plain["subgrids"]] == [None] * len(drawn["subgrids"])
    for data in (drawn, plain):
        del data["figures"]
        for sub in data["subgrids"]:
            del sub["figure"]
    assert plain == drawn
    assert not list(bare.glob("*.png"))
    text = path.read_text()
    assert "![" not in text and text.count("cosim sweep --no-figures") == 1
    assert (bare / "runs.csv").read_bytes() == (folder / "runs.csv").read_bytes()
