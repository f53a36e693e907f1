"""Study definitions: the TOML parser, the grid it spans, the runs' parameters, its errors."""

import itertools
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.paper.disturbance import STREAM, Disturbance, DisturbanceError, draw_uniform
from cosim.paper.scenarios import SCENARIOS
from plant_fmu.noise import NoiseGenerator
from table_model.model import BALL_DROP_IMPULSE
from cosim.studies.study import SIGMAS
from cosim.studies.study_file import StudyError, load_study, short_form, study_from_dict
from plant_fmu.parameters import DEFAULT_PARAMETERS as LINEAR_DEFAULTS
from plant_fmu.parameters import NONLINEAR_DEFAULT_PARAMETERS as NONLINEAR_DEFAULTS

REPO = Path(__file__).resolve().parents[1]
STUDIES = REPO / "studies"


def base(**extra):
    data = {"name": "t", "scenario": "experiment", "methods": ["proposed", "conventional"],
            "seeds": 3, "grid": [{"controller.dV_threshold": [-1e6, 0.0]}]}
    data.update(extra)
    return data


def without_draw(plant):
    """A run's plant parameters without the disturbance's draw (impulse and its time)."""
    return {k: v for k, v in plant.items() if k not in ("impulse", "impulse_time")}


def json_key(params):
    """A run's (plant, controller) parameters as one hashable text."""
    return json.dumps(params, sort_keys=True)


def as_key(value):
    """A cell value as a comparable key: numbers as floats, a plant model as its name."""
    return value if isinstance(value, str) else float(value)


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- the grid ----------------------------------------------------------------------------------

def test_shipped_robustness_study_spans_the_union_of_its_sub_grids():
    study = load_study(STUDIES / "robustness.toml")
    raw = tomllib.loads((STUDIES / "robustness.toml").read_text(encoding="utf-8"))
    experiment = {c.key: c for c in SCENARIOS["experiment"].cases}

    def base_value(name):          # the experiment's value, the same for both methods
        if name == "plant":
            return "linear"        # the study-level plant (the key's default)
        role, bare = name.split(".", 1)
        if name == "plant.noise_scale":
            return 1.0
        # A nonlinear-only parameter's base is the nonlinear plant's default.
        values = {({**NONLINEAR_DEFAULTS, **LINEAR_DEFAULTS, **experiment[m].plant}
                   if role == "plant" else
                   {**CONTROLLER_DEFAULTS, **experiment[m].controller})[bare]
                  for m in ("proposed", "conventional")}
        assert len(values) == 1
        return values.pop()

    names = list(dict.fromkeys(n for grid in raw["grid"] for n in grid))
    expected = set()
    for grid in raw["grid"]:
        axes = [[base_value(n) * f for f in spec["scale"]] if isinstance(spec, dict) else spec
                for n, spec in grid.items()]
        for combo in itertools.product(*axes):
            point = {n: base_value(n) for n in names} | dict(zip(grid, combo))
            expected.add(tuple(as_key(point[n]) for n in names))
    got = [tuple(as_key(c[n]) for n in names) for c in study.cells]
    assert len(got) == len(set(got)) == len(expected)      # shared points are one cell
    assert set(got) == expected
    assert study.parameters == tuple(names)
    assert len(study.seeds) >= 100 and study.n_runs == len(expected) * 2 * len(study.seeds)
    assert study.n_runs >= 2000
    for grid, sub in zip(raw["grid"], study.subgrids):
        assert sub.parameters == tuple(grid)
        sizes = [len(v["scale"] if isinstance(v, dict) else v) for v in grid.values()]
        assert len(sub.cells) == len(set(sub.cells)) == int(np.prod(sizes))


def test_reduced_study_is_the_same_grid_with_few_seeds():
    full = load_study(STUDIES / "robustness.toml")
    reduced = load_study(STUDIES / "robustness_reduced.toml")
    assert reduced.name == "robustness_reduced"
    assert reduced.cells == full.cells and reduced.methods == full.methods
    assert 2 <= len(reduced.seeds) < len(full.seeds)


def test_every_cell_holds_every_varied_parameter_with_its_base_value():
    study = study_from_dict(base(grid=[{"controller.dV_threshold": [-1e6, -1.5e5]},
                                       {"plant.L": [0.02, 0.03]}]))
    assert study.parameters == ("controller.dV_threshold", "plant.L")
    # the experiment's threshold is -1.5e5 and the plant's L 20 ms: (-1.5e5, 0.02) is shared
    assert [tuple(c.values()) for c in study.cells] == [(-1e6, 0.02), (-1.5e5, 0.02),
                                                        (-1.5e5, 0.03)]
    assert [g.cells for g in study.subgrids] == [(0, 1), (1, 2)]


def test_base_value_is_none_where_the_methods_differ():
    # the proposed method's T_u is 5 ms, the conventional one's 20 ms
    study = study_from_dict(base(grid=[{"plant.L": [0.02, 0.03]},
                                       {"controller.T_u": [0.005]}]))
    assert study.base["controller.T_u"] is None
    _, controller = study.run_parameters(0, "conventional", 1)
    assert controller["T_u"] == SCENARIOS["experiment"].cases[1].controller["T_u"] == 0.02


def test_scale_form_multiplies_the_base_value():
    study = study_from_dict(base(grid=[{"plant.b_u": {"scale": [0.8, 1.25]}}]))
    assert [c["plant.b_u"] for c in study.cells] == [LINEAR_DEFAULTS["b_u"] * 0.8,
                                                     LINEAR_DEFAULTS["b_u"] * 1.25]


# -- the runs' parameters ----------------------------------------------------------------------

def test_mismatch_changes_the_plant_and_keeps_the_controllers_design_value():
    study = study_from_dict(base(grid=[{"plant.b_u": [2.0e9]}]))
    plant, controller = study.run_parameters(0, "proposed", 7)
    assert plant["b_u"] == 2.0e9 and plant["seed"] == 7
    # the controller gets no b_u: its FMU keeps the design value
    assert "b_u" not in controller and CONTROLLER_DEFAULTS["b_u"] != 2.0e9


def test_noise_scale_multiplies_every_sigma():
    study = study_from_dict(base(grid=[{"plant.noise_scale": [0.0, 2.5]}],
                                 set={"plant.sigma_z": 1e-5}))
    zero, _ = study.run_parameters(0, "proposed", 1)
    scaled, _ = study.run_parameters(1, "conventional", 1)
    assert all(zero[s] == 0.0 for s in SIGMAS)
    assert scaled["sigma_z"] == 2.5e-5
    for s in SIGMAS[1:]:
        assert scaled[s] == 2.5 * LINEAR_DEFAULTS[s]
    assert scaled["sensor_noise"] is True          # the experiment's own setting stays


def test_run_parameters_are_the_case_then_set_then_the_cell():
    study = study_from_dict(base(set={"controller.kalman": False},
                                 grid=[{"controller.dV_threshold": [-2e5]}]))
    plant, controller = study.run_parameters(0, "proposed", 4)
    case = SCENARIOS["experiment"].cases[0]
    assert controller == {**case.controller, "kalman": False, "dV_threshold": -2e5}
    # The default disturbance draws the impulse around the case's (plant defaults: 0.757 N s
    # at 1 s): J uniform within +-20 %, its time over one controller period (20 ms).
    u1, u2 = draw_uniform(4)
    assert plant == {**case.plant, "seed": 4,
                     "impulse": pytest.approx(BALL_DROP_IMPULSE * (0.8 + 0.4 * u1), rel=1e-12),
                     "impulse_time": pytest.approx(1.0 + 0.020 * u2, rel=1e-12)}
    # The paper's fixed impulse leaves the case's parameters as they are (no impulse key:
    # the runs and their ids are those of the studies before the distribution).
    fixed = study_from_dict(base(set={"controller.kalman": False}, disturbance="fixed",
                                 grid=[{"controller.dV_threshold": [-2e5]}]))
    assert fixed.run_parameters(0, "proposed", 4) == ({**case.plant, "seed": 4}, controller)


def test_seeds_count_list_and_first_seed():
    assert study_from_dict(base(seeds=3)).seeds == (1, 2, 3)     # as cosim run's runs 1..N
    assert study_from_dict(base(seeds=2, first_seed=10)).seeds == (10, 11)
    assert study_from_dict(base(seeds=[5, 9])).seeds == (5, 9)


def test_short_form_types_values_like_the_parameter():
    study = short_form("x", "experiment", "proposed", ["controller.kalman=true,false",
                                                       "controller.step4_range=2"],
                       seeds=2, metrics="rmse,settles")
    assert [tuple(c.values()) for c in study.cells] == [(True, 2), (False, 2)]
    assert study.metrics == ("rmse", "settles") and study.methods == ("proposed",)


def test_extends_takes_the_parent_keys(tmp_path):
    write(tmp_path, 'name = "a"\nscenario = "impulse"\nmethods = ["proposed", "exact"]\n'
                    'seeds = 50\n[[grid]]\n"plant.z0" = [0.0, 1e-4]\n', "a.toml")
    child = load_study(write(tmp_path, 'extends = "a.toml"\nname = "b"\nseeds = 2\n', "b.toml"))
    assert (child.name, child.scenario, child.methods, child.seeds) == \
        ("b", "impulse", ("proposed", "exact"), (1, 2))
    assert [c["plant.z0"] for c in child.cells] == [0.0, 1e-4]


# -- errors: one line, naming what is wrong ----------------------------------------------------

@pytest.mark.parametrize("change, words", [
    ({"grid": [{"controller.foo": [1.0]}]}, ["controller", "'foo'"]),
    ({"grid": [{"controller.kalman": [1.5]}]}, ["controller.kalman", "1.5", "true or false"]),
    ({"grid": [{"controller.step4_range": [1.5]}]}, ["step4_range", "an integer"]),
    ({"grid": [{"plant.L": ["0.02"]}]}, ["plant.L", "'0.02'", "a number"]),
    ({"grid": [{"plant.L": [True]}]}, ["plant.L", "True", "a number"]),
    ({"grid": []}, ["grid is empty"]),
    ({"grid": [{}]}, ["grid", "empty"]),
    ({"grid": [{"plant.L": []}]}, ["plant.L", "no values", "empty"]),
    ({"grid": [{"controller.seed": [1, 2]}]}, ["controller", "'seed'", "plant FMU"]),
    ({"grid": [{"plant.dV_threshold": [0.0]}]}, ["'dV_threshold'", "controller FMU"]),
    ({"grid": [{"plant.seed": [1, 2]}]}, ["plant.seed", "seeds"]),
    ({"grid": [{"controller.method": [1]}]}, ["controller.method", "methods"]),
    ({"grid": [{"dV_threshold": [0.0]}]}, ["controller.dV_threshold"]),
    ({"metrics": ["rmse", "rmsd"]}, ["'rmsd'", "rmse, convergence_time"]),
    ({"methods": ["proposed", "exact"]}, ["'exact'", "proposed, conventional"]),
    ({"scenario": "experimnt"}, ["'experimnt'", "experiment"]),
    ({"scenario": "pulse", "methods": ["pulse_5ms"]}, ["open loop"]),
    ({"seeds": 0}, ["seeds", "0"]),
    ({"confidence": 95}, ["confidence", "95"]),
    ({"engine": "gpu"}, ["engine", "'gpu'", "fmu, inprocess"]),
    ({"name": "a b"}, ["name", "'a b'"]),
    ({"color": "red"}, ["'color'"]),
    ({"set": {"controller.dV_threshold": 0.0}}, ["controller.dV_threshold", "[set]"]),
    ({"grid": [{"plant.b_u": {"scale": [0.5, "x"]}}]}, ["plant.b_u", "'x'"]),
])
def test_bad_definitions_fail_in_one_line_naming_the_mistake(change, words):
    with pytest.raises(StudyError) as info:
        study_from_dict(base(**change), "s.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("s.toml")
    for word in words:
        assert word in text, text


def test_bad_toml_and_missing_file_name_the_file(tmp_path):
    with pytest.raises(StudyError, match=r"s\.toml: not valid TOML"):
        load_study(write(tmp_path, "name = \n"))
    with pytest.raises(StudyError, match="no study file"):
        load_study(tmp_path / "missing.toml")


def test_short_form_refuses_bad_values_in_one_line():
    with pytest.raises(StudyError, match=r"controller\.dV_threshold = 'abc': expected a number"):
        short_form("x", "experiment", "proposed", ["controller.dV_threshold=abc"])
    with pytest.raises(StudyError, match="no values"):
        short_form("x", "experiment", "proposed", ["controller.dV_threshold="])


# -- the plant model: study key and grid axis --------------------------------------------------

NONLINEAR_ONLY = sorted(set(NONLINEAR_DEFAULTS) - set(LINEAR_DEFAULTS))
LINEAR_ONLY = sorted(set(LINEAR_DEFAULTS) - set(NONLINEAR_DEFAULTS))


def test_the_study_plant_is_every_cells_and_is_recorded():
    linear = study_from_dict(base())
    nonlinear = study_from_dict(base(plant="nonlinear"))
    assert linear.plant == "linear" and nonlinear.plant == "nonlinear"
    assert [nonlinear.plant_model(i) for i in range(len(nonlinear.cells))] == ["nonlinear"] * 2
    assert nonlinear.plant_models == ("nonlinear",) and linear.plant_models == ("linear",)
    assert "plant" not in nonlinear.cells[0]               # not an axis: not in the cells
    assert nonlinear.definition()["plant"] == "nonlinear"
    assert linear.definition()["plant"] == "linear"


def test_a_plant_axis_puts_the_model_into_the_cells_with_the_study_plant_as_base():
    study = study_from_dict(base(grid=[{"plant.L": [0.015, 0.02]},
                                       {"plant": ["linear", "nonlinear"],
                                        "plant.noise_scale": [0.0, 1.0]}]))
    assert study.parameters == ("plant.L", "plant", "plant.noise_scale")
    assert study.base["plant"] == "linear"
    # (linear, 1.0) at L = 20 ms is the base cell, shared with the first sub-grid
    assert [tuple(c.values()) for c in study.cells] == [
        (0.015, "linear", 1.0), (0.02, "linear", 1.0), (0.02, "linear", 0.0),
        (0.02, "nonlinear", 0.0), (0.02, "nonlinear", 1.0)]
    assert [study.plant_model(i) for i in range(5)] == ["linear"] * 3 + ["nonlinear"] * 2
    assert study.subgrids[1].cells == (2, 1, 3, 4)       # the product, plant first
    assert study.plant_models == ("linear", "nonlinear")


def test_run_parameters_are_those_of_the_cells_plant_model():
    study = study_from_dict(base(grid=[{"plant.b_u": {"scale": [0.8, 1.0]}},
                                       {"plant": ["linear", "nonlinear"],
                                        "plant.noise_scale": [0.0, 2.0]}]))
    cell = {tuple(c.values()): i for i, c in enumerate(study.cells)}
    b_u = LINEAR_DEFAULTS["b_u"]
    lin, _ = study.run_parameters(cell[(b_u, "linear", 2.0)], "proposed", 5)
    nl, controller = study.run_parameters(cell[(b_u, "nonlinear", 2.0)], "proposed", 5)
    # the linear plant keeps b_u at its base value; the nonlinear one has no b_u to get
    assert without_draw(lin) == {"sensor_noise": True, "b_u": b_u, "seed": 5,
                                 **{s: 2.0 * LINEAR_DEFAULTS[s] for s in SIGMAS}}
    assert without_draw(nl) == {"sensor_noise": True, "seed": 5,
                                **{s: 2.0 * NONLINEAR_DEFAULTS[s] for s in SIGMAS}}
    assert set(nl) <= set(NONLINEAR_DEFAULTS)
    case = SCENARIOS["experiment"].cases[0]
    assert controller == dict(case.controller)          # the controller is the same
    off, _ = study.run_parameters(cell[(0.8 * b_u, "linear", 1.0)], "conventional", 1)
    assert off["b_u"] == 0.8 * b_u


def test_parameters_of_the_nonlinear_plant_are_typed_by_its_defaults():
    study = study_from_dict(base(grid=[{"plant": ["nonlinear"], "plant.tau_v": [0, 0.005],
                                        "plant.P_s": [5e5]},
                                       {"plant.L": [0.015]}]))
    assert study.base["plant.tau_v"] == NONLINEAR_DEFAULTS["tau_v"]
    values = [c["plant.tau_v"] for c in study.cells]
    assert values == [0.0, 0.005, NONLINEAR_DEFAULTS["tau_v"]]
    assert all(isinstance(v, float) for v in values)      # 0 became 0.0: a real parameter
    nl, _ = study.run_parameters(1, "proposed", 1)
    assert (nl["tau_v"], nl["P_s"], nl["L"]) == (0.005, 5e5, 0.02)
    lin, _ = study.run_parameters(2, "proposed", 1)       # the linear cell of plant.L
    assert lin["L"] == 0.015 and not set(lin) & set(NONLINEAR_ONLY)
    with pytest.raises(StudyError, match=r"plant\.tau_v = True: expected a number"):
        study_from_dict(base(plant="nonlinear", grid=[{"plant.tau_v": [True]}]))


def test_the_shipped_robustness_study_runs_its_linear_cells_as_before():
    """The plant sub-grids add five nonlinear cells; the other cells' runs are unchanged."""
    raw = tomllib.loads((STUDIES / "robustness.toml").read_text(encoding="utf-8"))
    assert raw["grid"][-2:] == [{"plant": ["linear", "nonlinear"], "plant.noise_scale": [0.0, 1.0]},
                                {"plant": ["nonlinear"], "plant.tau_v": [0.0, 0.001, 0.004]}]
    study = load_study(STUDIES / "robustness.toml")
    before = study_from_dict({**raw, "grid": raw["grid"][:-2]})
    nonlinear = [i for i in range(len(study.cells)) if study.plant_model(i) == "nonlinear"]
    assert len(study.cells) == len(before.cells) + 5 == 48 and len(nonlinear) == 5
    old = {json_key(before.run_parameters(i, m, 1)) for i in range(len(before.cells))
           for m in before.methods}
    new = {json_key(study.run_parameters(i, m, 1)) for i in range(len(study.cells))
           for m in study.methods if i not in nonlinear}
    assert new == old
    for i in nonlinear:
        plant, _ = study.run_parameters(i, "proposed", 1)
        assert set(plant) <= set(NONLINEAR_DEFAULTS) and "b_u" not in plant
        scale = study.cells[i]["plant.noise_scale"]
        assert plant["sigma_z"] == scale * NONLINEAR_DEFAULTS["sigma_z"]


def test_the_shipped_nonlinear_study():
    study = load_study(STUDIES / "nonlinear.toml")
    assert (study.name, study.scenario, study.methods, study.build) == \
        ("nonlinear", "impulse", ("proposed", "conventional", "exact"), "native")
    assert len(study.seeds) == 20 and study.n_runs == 7 * 3 * 20
    assert [(c["plant"], c["plant.sensor_noise"], c["plant.tau_v"]) for c in study.cells] == [
        ("linear", False, 0.002), ("linear", True, 0.002), ("nonlinear", False, 0.002),
        ("nonlinear", True, 0.002), ("nonlinear", True, 0.0), ("nonlinear", True, 0.001),
        ("nonlinear", True, 0.004)]
    first = study.run_parameters(0, "exact", 7)[0]
    assert without_draw(first) == {"sensor_noise": False, "seed": 7}  # no tau_v
    assert without_draw(study.run_parameters(4, "exact", 7)[0]) == {
        "sensor_noise": True, "seed": 7, "tau_v": 0.0}
    plant, _ = study.run_parameters(3, "exact", 7)
    assert without_draw(plant) == {"sensor_noise": True, "seed": 7, "tau_v": 0.002}
    # Seed 7's impulse is the same in every cell and for every method (paired comparisons).
    assert study.disturbance.distribution == "uniform"
    assert {(p["impulse"], p["impulse_time"]) for p in
            (study.run_parameters(i, m, 7)[0] for i in range(7) for m in study.methods)} == {
        (first["impulse"], first["impulse_time"])}


@pytest.mark.parametrize("change, words", [
    # a linear coefficient off its base value in a nonlinear cell
    ({"grid": [{"plant.L": [0.015]}, {"plant": ["linear", "nonlinear"],
                                      "plant.b_u": [1.2e9, LINEAR_DEFAULTS["b_u"]]}]},
     ["s.toml: grid[1]: plant.b_u = 1200000000.0", "linear plant only",
      "the nonlinear plant has no b_u"]),
    ({"plant": "nonlinear", "grid": [{"plant.c_m": {"scale": [0.5, 1.0]}}]},
     ["s.toml: grid: plant.c_m", "the nonlinear plant has no c_m"]),
    # a physical parameter off its base value in a linear cell
    ({"grid": [{"plant.tau_v": [0.001]}]},
     ["grid: plant.tau_v = 0.001", "nonlinear plant only", "the linear plant has no tau_v"]),
    ({"set": {"plant.tau_v": 0.001}, "grid": [{"plant": ["linear", "nonlinear"]}]},
     ["set: plant.tau_v = 0.001", "the linear plant has no tau_v"]),
    ({"plant": "quadratic"}, ["plant = 'quadratic'", "linear, nonlinear"]),
    ({"plant": ["linear"]}, ["plant = ['linear']", "linear, nonlinear"]),
    ({"grid": [{"plant": ["linear", "physical"]}]},
     ["grid: plant = 'physical'", "linear, nonlinear"]),
    ({"grid": [{"plant": [1]}]}, ["plant = 1", "a plant model"]),
    ({"grid": [{"plant": ["linear", "linear"]}]}, ["plant", "repeats a value"]),
    ({"grid": [{"plant": {"scale": [1.0]}}]}, ["plant = {scale = ...}", "real parameter"]),
    ({"set": {"plant": "nonlinear"}}, ["set: plant", "study's key plant"]),
    ({"grid": [{"plant.tau_w": [0.1]}]}, ["the plant has no parameter 'tau_w'", "tau_v"]),
])
def test_plant_model_mistakes_fail_in_one_line_naming_them(change, words):
    with pytest.raises(StudyError) as info:
        study_from_dict(base(**change), "s.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("s.toml")
    for word in words:
        assert word in text, text


def test_with_plant_replaces_the_study_plant_and_checks_the_cells():
    study = study_from_dict(base(grid=[{"plant.L": [0.015, 0.02]}]))
    nl = study.with_plant("nonlinear")
    assert nl.plant_models == ("nonlinear",) and nl.cells == study.cells
    assert without_draw(nl.run_parameters(0, "proposed", 3)[0]) == {
        "sensor_noise": True, "L": 0.015, "seed": 3}
    with pytest.raises(StudyError, match=r"^--plant nonlinear: grid: plant\.b_u = 2\.0"):
        study_from_dict(base(grid=[{"plant.b_u": [2.0]}])).with_plant("nonlinear")
    axis = study_from_dict(base(grid=[{"plant": ["linear", "nonlinear"]}]))
    with pytest.raises(StudyError, match=r"^--plant linear: the study's grid has a plant axis"):
        axis.with_plant("linear")
    with pytest.raises(StudyError, match=r"plant = 'cubic': expected a plant model, one of "
                                         r"linear, nonlinear"):
        study.with_plant("cubic")


def test_short_form_takes_the_plant_axis_and_the_plant():
    study = short_form("x", "impulse", "proposed", ["plant=linear,nonlinear"], seeds=1)
    assert [c["plant"] for c in study.cells] == ["linear", "nonlinear"]
    assert short_form("y", "impulse", "proposed", ["plant.tau_v=0,0.01"],
                      plant="nonlinear").plant_models == ("nonlinear",)
    with pytest.raises(StudyError, match=r"--param: plant = 'cubic': expected a plant model"):
        short_form("z", "impulse", "proposed", ["plant=linear,cubic"])


# --- the disturbance --------------------------------------------------------------------------

def test_draws_are_the_specified_generator_on_its_own_stream():
    # Two uniforms of xoshiro256** seeded by splitmix64 with seed ^ STREAM, in that order;
    # not the sensor noise's stream of the same seed.
    for seed in (0, 1, 17, 2**31 - 1):
        rng = NoiseGenerator(seed ^ STREAM)
        assert draw_uniform(seed) == (rng.uniform(), rng.uniform())
        assert draw_uniform(seed)[0] != NoiseGenerator(seed).uniform()
    d = Disturbance("uniform", impulse_spread=0.1, impulse_window=0.005)
    u1, u2 = draw_uniform(3)
    assert d.draw(3, 2.0, 0.5, 0.020) == (1.8 + 0.4 * u1, 0.5 + 0.005 * u2)
    assert Disturbance("fixed").draw(3, 2.0, 0.5, 0.020) == (2.0, 0.5)


def test_uniform_draws_cover_their_ranges_evenly():
    d = Disturbance()
    draws = np.array([d.draw(seed, 0.757, 1.0, 0.020) for seed in range(1, 2001)])
    assert draws[:, 0].min() >= 0.757 * 0.8 and draws[:, 0].max() < 0.757 * 1.2
    assert draws[:, 1].min() >= 1.0 and draws[:, 1].max() < 1.02
    # Uniform: each tenth of the ranges holds about a tenth (binomial sd 6.7 of 200).
    for column, (lo, hi) in ((0, (0.757 * 0.8, 0.757 * 1.2)), (1, (1.0, 1.02))):
        counts, _ = np.histogram(draws[:, column], bins=10, range=(lo, hi))
        assert counts.min() > 160 and counts.max() < 240, counts
    # The two coordinates are not correlated.
    assert abs(np.corrcoef(draws.T)[0, 1]) < 0.1


@pytest.mark.parametrize("spec, words", [
    ("gauss", ["disturbance: distribution 'gauss' does not exist", "fixed, uniform"]),
    ({"impulse_spread": -0.1}, ["impulse_spread = -0.1", "range empty"]),
    ({"impulse_spread": 1.5}, ["impulse_spread = 1.5", "negative impulses"]),
    ({"impulse_spread": "wide"}, ["impulse_spread = 'wide'", "a number"]),
    ({"impulse_window": -0.01}, ["impulse_window = -0.01", "duration >= 0"]),
    ({"impulse_window": 4.5}, ["the impulse time [1, 5.5) s lies outside the run (0 ... 5 s)"]),
    ({"seed": 3}, ["disturbance: unknown key 'seed'", "distribution, impulse_spread"]),
    (3, ["disturbance = 3", "expected a distribution"]),
])
def test_disturbance_mistakes_fail_in_one_line_before_any_run(spec, words):
    with pytest.raises(StudyError) as info:
        study_from_dict(base(disturbance=spec), "s.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("s.toml")
    for word in words:
        assert word in text, text


def test_an_impulse_time_outside_the_run_is_refused_for_fixed_and_drawn_impulses():
    with pytest.raises(StudyError, match=r"cell 1 \(proposed\): disturbance fixed: the impulse "
                                         r"time 6 s lies outside the run \(0 \.\.\. 5 s\)$"):
        study_from_dict(base(disturbance="fixed", grid=[{"plant.impulse_time": [1.0, 6.0]}]),
                        "s.toml")
    # 4.99 + 20 ms ends after the run; no ball (impulse 0) has no time to check.
    with pytest.raises(StudyError, match=r"\[4\.99, 5\.01\) s lies outside the run"):
        study_from_dict(base(set={"plant.impulse_time": 4.99}), "s.toml")
    study_from_dict(base(set={"plant.impulse_time": 9.0, "plant.impulse": 0.0}))
    with pytest.raises(DisturbanceError, match="does not exist"):
        Disturbance("normal")


def test_valve_lag_longer_than_L_is_refused_before_any_run():
    nl = {"plant": "nonlinear", "grid": [{"plant.tau_v": [0.002, 0.025]}]}
    with pytest.raises(StudyError, match=r"^s\.toml: cell 1 \(proposed\): the valve lag tau_v "
                                         r"= 0\.025 s is longer than the transport delay "
                                         r"L = 0\.02 s"):
        study_from_dict(base(**nl), "s.toml")
    # The other reading (the lag on top of L) has no such bound.
    study = study_from_dict(base(**nl, set={"plant.tau_v_in_L": False}))
    assert study.run_parameters(1, "proposed", 1)[0]["tau_v"] == 0.025


def test_a_disturbance_axis_runs_fixed_and_drawn_cells_on_the_same_seeds():
    study = study_from_dict(base(grid=[{"disturbance": ["fixed", "uniform"]}], seeds=4))
    assert study.cells == ({"disturbance": "fixed"}, {"disturbance": "uniform"})
    for seed in study.seeds:
        fixed, _ = study.run_parameters(0, "conventional", seed)
        drawn, _ = study.run_parameters(1, "conventional", seed)
        assert "impulse" not in fixed and without_draw(drawn) == fixed
        u1 = draw_uniform(seed)[0]
        assert drawn["impulse"] == pytest.approx(BALL_DROP_IMPULSE * (0.8 + 0.4 * u1))
    with pytest.raises(StudyError, match="grid: disturbance = 'gamma': expected a distribution, "
                                         "one of fixed, uniform"):
        study_from_dict(base(grid=[{"disturbance": ["fixed", "gamma"]}]))
    with pytest.raises(StudyError, match="^--disturbance fixed: the study's grid has a "
                                         "disturbance axis"):
        study.with_disturbance("fixed")
    assert study_from_dict(base()).with_disturbance("fixed").disturbance.random is False


def test_the_drawn_impulse_is_centred_on_the_cells_own_value():
    study = study_from_dict(base(grid=[{"plant.impulse": [0.5, 1.0]}]))
    for cell, J in ((0, 0.5), (1, 1.0)):
        plant, _ = study.run_parameters(cell, "proposed", 2)
        assert plant["impulse"] == pytest.approx(J * (0.8 + 0.4 * draw_uniform(2)[0]))


def test_the_shipped_studies_draw_the_impulse():
    for name in ("robustness.toml", "robustness_reduced.toml", "nonlinear.toml"):
        assert load_study(STUDIES / name).disturbance == Disturbance("uniform"), name
    study = load_study(STUDIES / "disturbance.toml")
    assert study.cells == ({"disturbance": "fixed"}, {"disturbance": "uniform"})
    assert study.seeds == tuple(range(1, 101)) and study.scenario == "experiment"
    # The base cell of the robustness study and the drawn cell here are the same runs (the
    # robustness cell names its base values, which are the plant's defaults).
    robust = load_study(STUDIES / "robustness.toml")
    base = next(i for i, c in enumerate(robust.cells) if all(
        c[p] == robust.base[p] for p in robust.parameters))
    for seed in (1, 50, 100):
        for method in ("proposed", "conventional"):
            ours, theirs = (s.run_parameters(cell, method, seed)
                            for s, cell in ((robust, base), (study, 1)))
            assert {**LINEAR_DEFAULTS, **ours[0]} == {**LINEAR_DEFAULTS, **theirs[0]}
            assert {**CONTROLLER_DEFAULTS, **ours[1]} == {**CONTROLLER_DEFAULTS, **theirs[1]}
