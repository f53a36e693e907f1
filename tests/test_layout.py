"""The output folder's layout (cosim/layout.py): one set of names for its writers and readers."""

import argparse
import re
from pathlib import Path

from cosim import layout
from cosim.cli import DEFAULT_STUDIES, SETTLING_ONLY, _variant, parse_settings, variant_folder
from cosim.paper.plant_comparison import FIGURE, NUMBERS
from cosim.studies.runs import write_runs

REPO = Path(__file__).resolve().parents[1]


def run_args(settings=(), seed=0, engine="fmu", fmi="2"):
    """The parsed ``cosim run`` arguments the variant depends on (no FMU given)."""
    return argparse.Namespace(seed=seed, set=list(settings), engine=engine,
                              fmus="python" if fmi == "2" else "native", plant="linear",
                              disturbance="fixed", plant_fmu=None, controller_fmu=None, fmi=fmi)


def variant(settings=(), **kwargs):
    return _variant(run_args(settings, **kwargs), None, parse_settings(settings))


def test_the_writers_write_the_names_the_layout_gives(tmp_path):
    assert write_runs(tmp_path, []) == tmp_path / layout.RUNS and (tmp_path / layout.RUNS).is_file()
    assert (FIGURE, NUMBERS) == (layout.LARGE_SIGNALS_FIGURE, layout.DEPARTURE)
    assert Path(DEFAULT_STUDIES) == Path(layout.DEFAULT_OUT) / layout.STUDIES
    # The nonlinear plant's scenarios: the variant folder of that plant model.
    assert variant_folder(plant="nonlinear") == layout.NONLINEAR
    assert layout.lottery_folder("impulse", "o") == Path("o", layout.LOTTERY, "impulse")
    assert layout.large_signals_folder("o") == Path("o", layout.NONLINEAR, layout.LARGE_SIGNALS)


def test_the_settling_mode_alone_goes_to_the_settling_folder():
    assert parse_settings(["settle=true"]) == SETTLING_ONLY
    for spelled in (["settle=true"], ["controller.settle=1"], ["settle = on"]):
        assert variant(spelled) == layout.SETTLING, spelled
    # With anything else changed it is a variant like any other; off is no settling run.
    assert variant(["settle=true"], seed=3) == "seed3_set-settle=true"
    assert variant(["settle=true", "impulse=0.5"]) == "set-impulse=0.5+settle=true"
    assert variant(["settle=true"], engine="inprocess") == "inprocess_set-settle=true"
    assert variant(["settle=false"]) == "set-settle=false"
    assert variant(["settle=true"], fmi="3") == "fmi3_set-settle=true"
    assert variant() is None


def test_the_main_job_types_no_output_path():
    """scripts/main.sh reaches out/ through the command line's defaults only."""
    commands = [line for line in (REPO / "scripts" / "main.sh").read_text().splitlines()
                if line.startswith("step ")]
    assert len(commands) > 10
    assert [c for c in commands if re.search(r"(^|[\s=/])out(/|\s|$)", c)] == []
    assert "step python -m cosim run all --set settle=true" in commands
    assert commands[-1] == "step python -m cosim run all --readme README.md"
