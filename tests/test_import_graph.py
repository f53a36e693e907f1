"""The layering of the project's packages, read from the source with ``ast`` (nothing imported).

- No import cycle between the top-level packages, nor between cosim's parts
  (its subpackages and top-level modules).
- The floors (docs/layout.md): table_model at the bottom, importing no other
  project package; fmu_support on it; the FMU packages on both and on nothing
  else of the project (no FMU package imports another, nor fmu_build; in
  particular the controller never imports the plant; the closed loop's table,
  closed_loop_fmu, is made of the plant's and the controller's); fmu_build, the catalogue
  and the builds, on table_model and fmu_support only (it names the FMU
  packages' modules, it does not import them); cosim above all. Inside cosim,
  the host (the loop and the FMU driver) and the provenance import no other
  part, and only ``python -m cosim`` imports the command line.
- Every FMU ships only the project packages its files import: the controller
  FMU carries no plant code.

Imports inside functions count as well; a failure names the file and line.
"""

import ast
import tomllib
import zipfile
from collections import defaultdict
from pathlib import Path, PurePosixPath

import pytest

from fmu_build.catalogue import CATALOGUE
from helpers import CONTROLLER

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("table_model", "fmu_support", "plant_fmu", "controller_fmu", "rate_transition_fmu",
            "closed_loop_fmu", "fmu_build", "cosim")
FMU_PACKAGES = ("plant_fmu", "controller_fmu", "rate_transition_fmu")
#: What each top-level package may import of the project (besides itself).
ALLOWED = {
    "table_model": set(),
    "fmu_support": {"table_model"},
    **{p: {"table_model", "fmu_support"} for p in FMU_PACKAGES},
    # the closed loop's table is made of the plant's and the controller's
    "closed_loop_fmu": {"table_model", "fmu_support", "plant_fmu", "controller_fmu"},
    "fmu_build": {"table_model", "fmu_support"},
    "cosim": {"table_model", "fmu_support", *FMU_PACKAGES, "closed_loop_fmu", "fmu_build"},
}


def module_name(path, root):
    parts = list(PurePosixPath(path.relative_to(root).as_posix()).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path, module, is_package):
    """``(line, imported module)`` of every import statement in a file, relative ones resolved.

    ``from a import b`` yields ``a`` and ``a.b`` (``b`` may be a module).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield node.lineno, target
            for alias in node.names:
                yield node.lineno, f"{target}.{alias.name}"


def project_imports(root, packages):
    """``[(file, line, importing module, imported module)]`` of the imports of ``packages``."""
    out = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            module = module_name(path, root)
            for line, target in imports(path, module, path.name == "__init__.py"):
                if target.split(".")[0] in PACKAGES:
                    out.append((path.relative_to(root).as_posix(), line, module, target))
    return out


def top(module):
    return module.split(".")[0]


def cosim_part(module):
    """cosim's part of a module: ``cosim.host``, ``cosim.cli``, ...; ``cosim`` for its __init__."""
    parts = module.split(".")
    return ".".join(parts[:2])


def find_cycle(edges):
    """One cycle of the graph ``{node: {node: evidence}}`` as a list of nodes, or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def describe_cycle(cycle, evidence):
    return " -> ".join(cycle) + "; " + "; ".join(
        f"{a} -> {b}: " + ", ".join(list(dict.fromkeys(evidence[a, b]))[:3])
        for a, b in zip(cycle, cycle[1:]))


def one_per_line(messages):
    """The messages, one per ``file:line`` (``from a import b`` gives ``a`` and ``a.b``)."""
    first = {}
    for text in messages:
        first.setdefault(text.split(": ")[0], text)
    return "\n".join(first.values())


@pytest.fixture(scope="module")
def graph():
    return project_imports(REPO, PACKAGES)


def test_the_packages_checked_are_the_ones_installed():
    with open(REPO / "pyproject.toml", "rb") as f:
        include = tomllib.load(f)["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {p.rstrip("*") for p in include} == set(PACKAGES)


def test_the_parser_resolves_relative_and_nested_imports(tmp_path):
    pkg = tmp_path / "cosim" / "paper"
    pkg.mkdir(parents=True)
    (tmp_path / "cosim" / "__init__.py").write_text("from . import host\n")
    (pkg / "__init__.py").write_text("from .runner import run\n")
    (pkg / "runner.py").write_text("import os\nfrom ..host import loop\n\n"
                                   "def f():\n    from plant_fmu.slave import X\n")
    found = {(f, line, m, t) for f, line, m, t in project_imports(tmp_path, ["cosim"])}
    assert ("cosim/paper/runner.py", 2, "cosim.paper.runner", "cosim.host") in found
    assert ("cosim/paper/runner.py", 2, "cosim.paper.runner", "cosim.host.loop") in found
    assert ("cosim/paper/runner.py", 5, "cosim.paper.runner", "plant_fmu.slave") in found
    assert ("cosim/paper/__init__.py", 1, "cosim.paper", "cosim.paper.runner") in found
    assert ("cosim/__init__.py", 1, "cosim", "cosim.host") in found
    assert not any(t == "os" for *_, t in found)
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_each_package_imports_only_the_layers_below_it(graph):
    wrong = [f"{f}:{line}: {m} imports {t} ({top(m)} may import only "
             f"{', '.join(sorted(ALLOWED[top(m)])) or 'no other project package'})"
             for f, line, m, t in graph
             if top(t) != top(m) and top(t) not in ALLOWED[top(m)]]
    assert not wrong, one_per_line(wrong)


def test_no_cycle_between_the_top_level_packages(graph):
    edges, evidence = defaultdict(set), defaultdict(list)
    for f, line, m, t in graph:
        if top(t) != top(m):
            edges[top(m)].add(top(t))
            evidence[top(m), top(t)].append(f"{f}:{line}")
    cycle = find_cycle(edges)
    assert cycle is None, describe_cycle(cycle, evidence)


def test_no_cycle_between_the_parts_of_cosim(graph):
    edges, evidence = defaultdict(set), defaultdict(list)
    for f, line, m, t in graph:
        a, b = cosim_part(m), cosim_part(t)
        if top(m) == top(t) == "cosim" and a != b and "cosim" not in (a, b):
            edges[a].add(b)
            evidence[a, b].append(f"{f}:{line}")
    assert {"cosim.host", "cosim.paper", "cosim.studies", "cosim.export"} <= set(edges) | {
        b for targets in edges.values() for b in targets}
    cycle = find_cycle(edges)
    assert cycle is None, describe_cycle(cycle, evidence)


def test_the_host_and_provenance_import_no_other_part_of_cosim_and_only_main_the_cli(graph):
    wrong = []
    for f, line, m, t in graph:
        if not (top(m) == top(t) == "cosim") or cosim_part(m) == cosim_part(t):
            continue
        if cosim_part(m) in ("cosim.host", "cosim.provenance"):
            wrong.append(f"{f}:{line}: {m} imports {t} ({cosim_part(m)} is cosim's bottom)")
        if cosim_part(t) == "cosim.cli" and m != "cosim.__main__":
            wrong.append(f"{f}:{line}: {m} imports {t} (only cosim.__main__ uses the CLI)")
    assert not wrong, one_per_line(wrong)


def test_the_controller_never_imports_the_plant(graph):
    wrong = [f"{f}:{line}: {m} imports {t}" for f, line, m, t in graph
             if top(m) == "controller_fmu" and top(t) == "plant_fmu"]
    assert not wrong, one_per_line(wrong)


@pytest.mark.parametrize("model", sorted(m for m in CATALOGUE if CATALOGUE[m].pythonfmu))
def test_each_built_fmu_ships_only_the_packages_its_code_imports(fmus, model, tmp_path):
    with zipfile.ZipFile(fmus[model]) as z:
        names = z.namelist()
        z.extractall(tmp_path, [n for n in names if n.startswith("resources/")])
    resources = tmp_path / "resources"
    shipped = {n.split("/")[1] for n in names
               if n.startswith("resources/") and n.count("/") >= 2 and n.split("/")[1] in PACKAGES}
    assert shipped == set(CATALOGUE[model].packages)
    wrong = [f"{model}.fmu/resources/{f}:{line}: {m} imports {t}, which it does not ship"
             for f, line, m, t in project_imports(resources, sorted(shipped))
             if top(t) not in shipped]
    assert not wrong, one_per_line(wrong)


def test_the_controller_fmu_ships_no_plant_code(fmus):
    with zipfile.ZipFile(fmus[CONTROLLER]) as z:
        names = z.namelist()
    assert any(PurePosixPath(n).parts[:2] == ("resources", "controller_fmu") for n in names)
    plant = [n for n in names if "plant_fmu" in PurePosixPath(n).parts]
    assert plant == [], plant
