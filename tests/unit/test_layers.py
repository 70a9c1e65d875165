"""The structure holds: one import name, layers that only point down, no
import cycle, a core that names no scenario, and a scenario that imports no
other. Read from the source with `ast` (imports inside functions count)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("camnet", "agents", "mesh", "runtime", "scenarios", "vehicle_links", "world_sim")
SCENARIO_WORDS = re.compile(r"coverage|tracking|tracker|stereo", re.IGNORECASE)

# What each layer may import of the project (its own package always): down only.
ALLOWED = {
    "mesh": set(),
    "runtime": {"mesh"},
    "vehicle_links": {"mesh", "runtime"},
    "agents": {"mesh", "runtime", "vehicle_links"},
    "world_sim": {"mesh", "runtime", "vehicle_links", "agents"},
    "scenarios": {"mesh", "runtime", "vehicle_links", "agents", "world_sim"},
    "camnet": {"mesh", "runtime", "vehicle_links", "agents", "world_sim", "scenarios"},
}
# runtime modules for the runs' outputs: below the scenarios, above every process's core
OUTPUT_KIT = {"runtime.recorder", "runtime.runfolder", "runtime.blueprint", "runtime.plots"}
# the core: what runs every scenario and may name none (the registry is where names live)
CORE = [*sorted((ROOT / "camnet").glob("*.py")), *sorted((ROOT / "runtime").glob("*.py")),
        *sorted((ROOT / "mesh").glob("*.py")), ROOT / "agents" / "process.py", ROOT / "agents" / "meshed.py",
        ROOT / "world_sim" / "process.py", ROOT / "world_sim" / "stepped.py"]
CORE = [p for p in CORE if p.name != "registry.py"]


def modules() -> dict[str, Path]:
    """Module name (as installed, without the `camnet.` of the folders
    outside camnet/) -> file."""
    out = {}
    for folder in FOLDERS:
        for f in (ROOT / folder).rglob("*.py"):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


MODULES = modules()


def imports_of(path: Path) -> list[str]:
    """Every module name an import in the file names (absolute form)."""
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import; write camnet.<folder>.<module>"
            names += [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
    return names


def resolve(name: str) -> str | None:
    """An imported name -> our module (folder-relative), or None if not ours."""
    if name == "camnet" or not name.startswith("camnet."):
        return None if name != "camnet" else "camnet"
    rest = name[len("camnet."):]
    cands = [rest] if rest.split(".")[0] in FOLDERS[1:] else [f"camnet.{rest}"]
    for c in cands:
        while c:
            if c in MODULES:
                return c
            c = c.rpartition(".")[0]
    return None


def graph() -> dict[str, set[str]]:
    edges = {}
    for mod, path in MODULES.items():
        targets = {resolve(n) for n in imports_of(path)}
        edges[mod] = {t for t in targets if t is not None and t != mod}
    return edges


EDGES = graph()


def test_every_project_import_is_under_camnet():
    bare = re.compile(r"^(?:agents|mesh|runtime|scenarios|vehicle_links|world_sim)(?:\.|$)")
    bad = [f"{mod}: {n}" for mod, path in MODULES.items() for n in imports_of(path) if bare.match(n)]
    assert not bad, bad


def test_no_import_cycle():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in EDGES[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in EDGES:
        if v not in index:
            strong(v)
    assert not cycles, cycles


def top(mod: str) -> str:
    return mod.split(".")[0]


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layers_point_down(layer):
    bad = []
    for mod, targets in EDGES.items():
        if top(mod) != layer:
            continue
        for t in targets:
            if top(t) != layer and top(t) not in ALLOWED[layer]:
                bad.append(f"{mod} -> {t}")
            if layer in ("mesh", "vehicle_links", "agents", "world_sim") and t in OUTPUT_KIT:
                bad.append(f"{mod} -> {t} (what records a run is not a process core's business)")
    assert not bad, bad


def test_a_scenario_imports_no_other_scenario():
    bad = [f"{m} -> {t}" for m, ts in EDGES.items() for t in ts
           if top(m) == top(t) == "scenarios" and m.split(".")[1] != t.split(".")[1] and len(t.split(".")) > 1]
    assert not bad, bad


@pytest.mark.parametrize("path", CORE, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_core_names_no_scenario(path):
    hits = [f"{path.relative_to(ROOT)}:{k}: {line.strip()}" for k, line in enumerate(path.read_text().splitlines(), 1)
            if SCENARIO_WORDS.search(line)]
    assert not hits, hits


def test_the_registry_knows_each_scenario_package_and_nothing_else():
    from camnet import registry

    packages = sorted(p.name for p in (ROOT / "scenarios").iterdir() if (p / "__init__.py").exists())
    assert sorted(registry.SCENARIOS) == packages
    for name in packages:
        assert registry.get(name).name == name
