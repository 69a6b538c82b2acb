"""The layout is the architecture: which layer may import which, read from every import statement in the tree.

Layers (docs/architecture.md): the model (simhub's root modules) <- the wire (simhub.wire) <-
the nodes (simhub.swarm, simhub.hub, simhub.hub_inbox); simhub <- agents (robot side, no torch) <- agents.learn
(torch); simhub <- tracker; simhub, agents, tracker <- replay <- shoal (the command line).
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("simhub", "agents", "tracker", "replay", "shoal")
NODES = {"simhub.swarm", "simhub.hub", "simhub.hub_inbox"}
MAX_LINES = 500


def modules() -> dict[str, Path]:
    """Every module of the five packages, by dotted name."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports(path: Path) -> set[str]:
    """Every module an import statement in `path` names (top level, in functions, under TYPE_CHECKING)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def layer(name: str) -> str:
    """The layer a module belongs to."""
    if name.startswith("simhub.wire"):
        return "wire"
    if name in NODES:
        return "nodes"
    if name.startswith("simhub"):
        return "model"
    if name.startswith("agents.learn"):
        return "learn"
    return name.split(".")[0]


FORBIDDEN = {
    "model": ("simhub.wire", "simhub.swarm", "simhub.hub", "zenoh", "mcap", "agents", "tracker", "replay", "shoal"),
    "wire": ("simhub.swarm", "simhub.hub", "agents", "tracker", "replay", "shoal"),
    "nodes": ("agents", "tracker", "replay", "shoal"),
    "agents": ("agents.learn", "torch", "tracker", "replay", "shoal"),
    "learn": ("tracker", "replay", "shoal"),
    "tracker": ("agents", "replay", "shoal", "torch"),
    "replay": ("shoal",),
    "shoal": (),
}


def _matches(imported: str, prefix: str) -> bool:
    return imported == prefix or imported.startswith(prefix + ".")


@pytest.mark.parametrize("name", sorted(modules()))
def test_each_module_imports_only_the_layers_beneath_it(name):
    path = modules()[name]
    bad = sorted(i for i in imports(path) for prefix in FORBIDDEN[layer(name)] if _matches(i, prefix))
    assert not bad, f"{path.relative_to(ROOT)} ({layer(name)}) imports {bad}"


def test_the_robot_side_runs_without_torch_even_indirectly():
    """Follow every import from the controller's modules: none reaches agents.learn or torch."""
    mods = modules()
    seen, todo = set(), ["agents.controller", "agents.registry", "agents.policy_file"]
    while todo:
        name = todo.pop()
        if name in seen or name not in mods:
            continue
        seen.add(name)
        for imported in imports(mods[name]):
            assert not _matches(imported, "torch") and not _matches(imported, "agents.learn"), (name, imported)
            todo.append(imported)
    assert "simhub.wire.messages" in seen  # the walk did reach the wire


def test_the_agent_command_starts_with_torch_unimportable():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from shoal.cli import build_parser\n"
        "args = build_parser().parse_args(['agent', '--id', '0'])\n"
        "assert args.policy == 'default' and 'agents.learn.train' not in sys.modules\n"
        "from agents import load_policy; load_policy('default')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_layering_check_catches_a_model_module_importing_the_wire(tmp_path):
    bad = tmp_path / "observation.py"
    bad.write_text("from simhub.wire.messages import FishObservation\n")
    offending = sorted(i for i in imports(bad) for p in FORBIDDEN["model"] if _matches(i, p))
    assert offending == ["simhub.wire.messages", "simhub.wire.messages.FishObservation"]


@pytest.mark.parametrize("name", sorted(modules()))
def test_no_module_is_over_500_lines(name):
    lines = len(modules()[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{name} has {lines} lines"


def test_every_package_folder_says_what_it_owns():
    for name, path in modules().items():
        if path.name == "__init__.py":
            doc = ast.get_docstring(ast.parse(path.read_text()))
            assert doc and "not built yet" not in doc, f"{name} has no (or a stale) docstring"
