"""Study definitions: the TOML parser, the grid it spans, the runs' parameters, its errors."""

import itertools
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.paper.scenarios import SCENARIOS
from cosim.studies.definition import SIGMAS, StudyError, load_study, short_form, study_from_dict
from plant_fmu.parameters import DEFAULT_PARAMETERS as PLANT_DEFAULTS
from plant_fmu.parameters import NONLINEAR_DEFAULT_PARAMETERS as NONLINEAR_DEFAULTS

REPO = Path(__file__).resolve().parents[1]
STUDIES = REPO / "studies"


def base(**extra):
    data = {"name": "t", "scenario": "experiment", "methods": ["proposed", "conventional"],
            "seeds": 3, "grid": [{"controller.dV_threshold": [-1e6, 0.0]}]}
    data.update(extra)
    return data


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
        values = {({**NONLINEAR_DEFAULTS, **PLANT_DEFAULTS, **experiment[m].plant}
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
    assert [c["plant.b_u"] for c in study.cells] == [PLANT_DEFAULTS["b_u"] * 0.8,
                                                     PLANT_DEFAULTS["b_u"] * 1.25]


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
        assert scaled[s] == 2.5 * PLANT_DEFAULTS[s]
    assert scaled["sensor_noise"] is True          # the experiment's own setting stays


def test_run_parameters_are_the_case_then_set_then_the_cell():
    study = study_from_dict(base(set={"controller.kalman": False},
                                 grid=[{"controller.dV_threshold": [-2e5]}]))
    plant, controller = study.run_parameters(0, "proposed", 4)
    case = SCENARIOS["experiment"].cases[0]
    assert controller == {**case.controller, "kalman": False, "dV_threshold": -2e5}
    assert plant == {**case.plant, "seed": 4}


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

NONLINEAR_ONLY = sorted(set(NONLINEAR_DEFAULTS) - set(PLANT_DEFAULTS))
LINEAR_ONLY = sorted(set(PLANT_DEFAULTS) - set(NONLINEAR_DEFAULTS))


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
    b_u = PLANT_DEFAULTS["b_u"]
    lin, _ = study.run_parameters(cell[(b_u, "linear", 2.0)], "proposed", 5)
    nl, controller = study.run_parameters(cell[(b_u, "nonlinear", 2.0)], "proposed", 5)
    # the linear plant keeps b_u at its base value; the nonlinear one has no b_u to get
    assert lin == {"sensor_noise": True, "b_u": b_u, "seed": 5,
                   **{s: 2.0 * PLANT_DEFAULTS[s] for s in SIGMAS}}
    assert nl == {"sensor_noise": True, "seed": 5,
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
        ("nonlinear", "impulse", ("proposed", "conventional", "exact"), "python")
    assert len(study.seeds) == 20 and study.n_runs == 7 * 3 * 20
    assert [(c["plant"], c["plant.sensor_noise"], c["plant.tau_v"]) for c in study.cells] == [
        ("linear", False, 0.002), ("linear", True, 0.002), ("nonlinear", False, 0.002),
        ("nonlinear", True, 0.002), ("nonlinear", True, 0.0), ("nonlinear", True, 0.001),
        ("nonlinear", True, 0.004)]
    assert study.run_parameters(0, "exact", 7)[0] == {"sensor_noise": False, "seed": 7}  # no tau_v
    assert study.run_parameters(4, "exact", 7)[0] == {"sensor_noise": True, "seed": 7,
                                                      "tau_v": 0.0}
    plant, _ = study.run_parameters(3, "exact", 7)
    assert plant == {"sensor_noise": True, "seed": 7, "tau_v": 0.002}


@pytest.mark.parametrize("change, words", [
    # a linear coefficient off its base value in a nonlinear cell
    ({"grid": [{"plant.L": [0.015]}, {"plant": ["linear", "nonlinear"],
                                      "plant.b_u": [1.2e9, PLANT_DEFAULTS["b_u"]]}]},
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
    assert nl.run_parameters(0, "proposed", 3)[0] == {"sensor_noise": True, "L": 0.015, "seed": 3}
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
