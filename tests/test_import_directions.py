"""Import directions (DESIGN §1): the vehicle imports neither the pilot nor the ground tools, the ground
tools need no learning code, the pilot needs none of the vehicle's internals (only the wire format,
the frames, the config loader and how to reach a vehicle)."""
from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what the pilot may import of sitl: small pure helpers shared over the link (DESIGN §1)
AGENT_MAY_USE = ("sitl.wire", "sitl.frames", "sitl.config", "sitl.launch", "sitl.schemas", "sitl.foxglove_server")
VEHICLE_INTERNALS = ("sitl.vehicle", "sitl.dynamics", "sitl.integrators", "sitl.mixer", "sitl.endpoint",
                     "sitl.cli", "sitl.recorder", "sitl.settings", "sitl.params", "sitl.streams",
                     "sitl.failsafe", "sitl.flights")


def imports_of(path: Path) -> set[str]:
    """Modules a source file imports (absolute names; ``from x import y`` also counts x.y)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def under(name: str, packages) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


@pytest.mark.parametrize("package,forbidden", [
    ("sitl", ("agent", "gcs_tools", "torch")),
    ("gcs_tools", ("agent", "torch")),
])
def test_sources_do_not_import_against_the_direction(package, forbidden):
    bad = {f"{p.relative_to(ROOT)}: {n}" for p in (ROOT / package).rglob("*.py")
           for n in imports_of(p) if under(n, forbidden)}
    assert not bad


def test_the_pilot_imports_only_shared_helpers_of_the_vehicle():
    bad = set()
    for p in (ROOT / "agent").rglob("*.py"):
        for n in imports_of(p):
            if under(n, ("sitl",)) and not under(n, AGENT_MAY_USE) and n not in ("sitl", "sitl.__version__"):
                bad.add(f"{p.relative_to(ROOT)}: {n}")
    assert not bad


@pytest.fixture
def loaded_after_importing(processes):
    """``loaded_after_importing(modules)``: every module a fresh interpreter holds after importing ``modules``."""
    def run(modules: list[str]) -> set[str]:
        code = ("import importlib, json, sys\n"
                f"for m in {modules!r}: importlib.import_module(m)\n"
                "print(json.dumps(sorted(sys.modules)))")
        out = processes.run(sys.executable, "-c", code, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        return set(json.loads(out.stdout))
    return run


def modules_of(package: str) -> list[str]:
    """Every module of ``package``, subpackages' too (agent.learner.x as well as agent.cli.fly)."""
    return [".".join(p.relative_to(ROOT).with_suffix("").parts) for p in sorted((ROOT / package).rglob("*.py"))
            if p.stem != "__init__"]


def test_ground_tools_load_no_learning_code(loaded_after_importing):
    loaded = loaded_after_importing(modules_of("gcs_tools"))
    assert not {m for m in loaded if under(m, ("agent", "torch"))}


def test_the_pilot_loads_none_of_the_vehicle_internals(loaded_after_importing):
    loaded = loaded_after_importing(modules_of("agent"))
    assert not {m for m in loaded if under(m, VEHICLE_INTERNALS)}
