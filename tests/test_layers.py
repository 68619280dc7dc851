"""ipd_zoo's subpackages stack in floors and no import runs up a floor.

fileio, core (and versions) <- tasks <- peers <- store <- envs <- the ``ipd_zoo`` package itself.
Read from the source with ``ast`` (nothing is imported), lazy imports inside functions included,
so a new import that climbs (peers importing the views, say) fails here, not in a cycle later.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Iterator

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ipd_zoo"

#: Each top-level part of ipd_zoo and its floor; a part may import only from lower floors.
FLOORS = {"fileio": 0, "core": 0, "versions": 0, "tasks": 1, "peers": 2, "store": 3, "envs": 4, "": 5}


def _module_name(path: Path) -> tuple[str, ...]:
    """The dotted name of a module file of ``ipd_zoo`` or ``agents`` (both at the repository root)."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return parts[:-1] if parts[-1] == "__init__" else parts


def _import_statements(path: Path) -> Iterator[tuple[int, tuple[str, ...], list[str]]]:
    """``(line, module, names)`` for every import in ``path``, lazy ones inside functions too,
    relative imports resolved; ``names`` are what a ``from`` import takes (none for ``import m``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, tuple(alias.name.split(".")), []
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            target = base + tuple(node.module.split(".")) if node.module else base
            yield node.lineno, target, [alias.name for alias in node.names]


def _imported(path: Path) -> list[tuple[int, tuple[str, ...]]]:
    """``(line, module)`` for every ipd_zoo module ``path`` imports, relative imports resolved."""
    found = []
    for line, target, names in _import_statements(path):
        if target == ("ipd_zoo",) and names:  # ``from .. import store``: the names are the modules
            found += [(line, target + (n,)) for n in names]
        else:
            found.append((line, target))
    return [(line, module) for line, module in found if module[:1] == ("ipd_zoo",)]


def _part(module: tuple[str, ...]) -> str:
    return module[1] if len(module) > 1 else ""


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_part_of_the_package_has_a_floor():
    parts = {_part(_module_name(path)) for path in _modules()}
    assert parts - set(FLOORS) == set(), "place each new part of ipd_zoo in FLOORS"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_no_import_runs_up_a_floor(path):
    here = _part(_module_name(path))
    climbing = [
        f"line {line}: {'.'.join(module)}"
        for line, module in _imported(path)
        if _part(module) != here and FLOORS[_part(module)] >= FLOORS[here]
    ]
    assert climbing == [], f"{path.name} ({here or 'ipd_zoo'}, floor {FLOORS[here]}) imports from a floor not below"


def test_the_walk_sees_relative_and_lazy_imports():
    """The check above could pass by seeing nothing: the walk must find the views' lazy import
    of the store and the peers' import of tasks."""
    pipeline = {module for _, module in _imported(PACKAGE / "envs" / "pipeline.py")}
    assert ("ipd_zoo", "store") in pipeline  # inside resolve_peers
    checker = {module for _, module in _imported(PACKAGE / "peers" / "checker.py")}
    assert ("ipd_zoo", "tasks") in checker


# ---------------------------------------------------------------------- agents
AGENTS = PACKAGE.parent / "agents"

#: agents' floors: learn <- methods <- evaluation <- runs <- training <- reporting, reproduction
#: <- apps <- the ``agents`` package itself. A part may import only from lower floors.
AGENT_FLOORS = {"learn": 0, "methods": 1, "evaluation": 2, "runs": 3, "training": 4, "reporting": 5,
                "reproduction": 5, "apps": 6, "": 7}


def _agents_imports(path: Path) -> list[tuple[int, tuple[str, ...]]]:
    """``(line, module)`` for every agents module ``path`` imports (``from . import x``: the module x)."""
    found = []
    for line, target, names in _import_statements(path):
        modules = [target + (n,) for n in names if _agents_file(target + (n,))]
        found += [(line, m) for m in modules] or [(line, target)]
    return [(line, module) for line, module in found if module[:1] == ("agents",)]


def _agents_file(module: tuple[str, ...]) -> Path | None:
    base = AGENTS.parent.joinpath(*module)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _agents_part(module: tuple[str, ...]) -> str:
    return module[1] if len(module) > 2 or (len(module) == 2 and (AGENTS / module[1]).is_dir()) else ""


def _agents_modules() -> list[Path]:
    return sorted(AGENTS.rglob("*.py"))


def test_every_part_of_agents_has_a_floor_and_no_loose_files():
    parts = {_agents_part(_module_name(path)) for path in _agents_modules()}
    assert parts - set(AGENT_FLOORS) == set(), "place each new part of agents in AGENT_FLOORS"
    loose = [p.name for p in AGENTS.glob("*.py") if p.name != "__init__.py"]
    assert loose == [], f"modules at the top of agents/ (put each in its floor's folder): {loose}"


@pytest.mark.parametrize("path", _agents_modules(), ids=lambda p: str(p.relative_to(AGENTS.parent)))
def test_no_agents_import_runs_up_a_floor(path):
    here = _agents_part(_module_name(path))
    climbing = [
        f"line {line}: {'.'.join(module)}"
        for line, module in _agents_imports(path)
        if _agents_part(module) != here and AGENT_FLOORS[_agents_part(module)] >= AGENT_FLOORS[here]
    ]
    assert climbing == [], f"{path.name} ({here or 'agents'}, floor {AGENT_FLOORS[here]}) imports from a floor not below"


def test_no_agents_modules_import_each_other_in_a_circle():
    """Within a floor too (lazy and type-checking imports included): no module reaches itself."""
    graph = {}
    for path in _agents_modules():
        me = _module_name(path)
        graph[me] = {m for _, m in _agents_imports(path) if _agents_file(m) and m != me and m != me[:len(m)]}
    state: dict[tuple, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return trail + [nxt]
            if nxt not in state and (found := visit(nxt, trail + [nxt])):
                return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            pytest.fail("import circle: " + " -> ".join(".".join(m) for m in cycle))


def test_the_agents_walk_sees_relative_lazy_and_module_imports():
    """The checks above could pass by seeing nothing."""
    run = {m for _, m in _agents_imports(AGENTS / "training" / "run.py")}
    assert ("agents", "learn", "ppo") in run and ("agents", "runs", "locks") in run
    plot = {m for _, m in _agents_imports(AGENTS / "apps" / "plot.py")}
    assert ("agents", "reporting", "figures") in plot  # ``from ..reporting import figures``, inside a function
