"""The settling studies pair with the studies without the mode, run for run."""

from pathlib import Path

import pytest

from cosim.studies.study_file import load_study

STUDIES = Path(__file__).resolve().parents[1] / "studies"
#: (the study with the settling mode, its twin without it, seeds)
TWINS = [("settling", "robustness", 100), ("settling_reduced", "robustness_reduced", 20),
         ("disturbance_settling", "disturbance", 100)]


@pytest.mark.parametrize("name, twin, seeds", TWINS)
def test_a_settling_study_is_its_twin_with_the_mode_on(name, twin, seeds):
    on, off = load_study(STUDIES / f"{name}.toml"), load_study(STUDIES / f"{twin}.toml")
    assert on.name == name and on.name != off.name and on.description != off.description
    assert (on.scenario, on.methods, on.seeds, on.engine, on.build, on.plant, on.disturbance) \
        == (off.scenario, off.methods, off.seeds, off.engine, off.build, off.plant,
            off.disturbance)
    assert len(on.seeds) == seeds and list(on.seeds) == list(range(1, seeds + 1))
    # the same cells, in the same order, with the same recorded values (the report pairs
    # cell i with cell i); the mode is fixed in every cell, not a cell's parameter
    assert on.cells == off.cells
    assert all("controller.settle" not in c for c in on.cells)
    assert "tail_switches" in on.metrics


def sampled(study, every):
    return [(c, m, s) for c in range(len(study.cells)) for m in study.methods
            for s in study.seeds[::every]]


@pytest.mark.parametrize("name, twin, every", [("settling_reduced", "robustness_reduced", 1),
                                               ("disturbance_settling", "disturbance", 1),
                                               ("settling", "robustness", 9)])
def test_every_run_has_its_twin_same_noise_same_impulse_and_the_mode_is_the_only_change(
        name, twin, every):
    on, off = load_study(STUDIES / f"{name}.toml"), load_study(STUDIES / f"{twin}.toml")
    impulses = set()
    for cell, method, seed in sampled(on, every):
        p_on, c_on = on.run_parameters(cell, method, seed)
        p_off, c_off = off.run_parameters(cell, method, seed)
        assert p_on == p_off, (cell, method, seed)          # seed, noise, drawn impulse
        assert c_on.pop("settle") is True
        assert c_off.get("settle", False) is False
        c_off.pop("settle", None)
        assert c_on == c_off, (cell, method, seed)
        impulses.add((p_on.get("impulse"), p_on.get("impulse_time")))
    # the seeds draw their impulse (the fixed cell of the disturbance study adds one more)
    assert len(impulses) >= len(on.seeds[::every])
