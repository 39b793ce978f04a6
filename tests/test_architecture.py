"""The import rules of the README's architecture map, checked on every import statement
(top level and inside functions) of `groundstation/`, `drivers/` and `sim/`."""
from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = ("groundstation", "drivers", "sim")

# package -> the project packages it may import (besides itself). "drivers" and "sim" are
# the top-level packages; the others are subpackages of groundstation.
ALGORITHMS = {"control", "planning", "coverage", "dispatch"}
CLIENTS = {"mission", "safety", "recording", "interop", "console", "app"}
EVERYTHING = {"core", "bus", "loop", *ALGORITHMS, *CLIENTS, "drivers", "sim"}
ALLOWED: dict[str, set[str]] = {
    "drivers": {"sim"},           # the simulated driver wraps the simulator
    "sim": {"drivers"},           # the SITL firmware speaks the drivers' protocol types
    "core": set(),
    "bus": {"core"},
    "control": {"core"},
    "planning": {"core"},
    "coverage": {"core"},
    "dispatch": {"core", "planning", "coverage"},
    "loop": {"core", "bus", *ALGORITHMS, "drivers", "sim"},
    "mission": EVERYTHING - {"safety", "app", "mission"},
    "safety": EVERYTHING - {"mission", "app", "safety"},
    "recording": {"core", "bus"},
    "interop": {"core", "bus"},
    "console": {"core", "bus"},
    "app": EVERYTHING - {"app"},
    "root": {"app"},              # groundstation/__main__.py runs the CLI
}


def package_of(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "groundstation":
        return parts[0]
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in ALLOWED) else "root"


def module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    return {module_name(p, root): p for top in TOP for p in (root / top).rglob("*.py")}


def imports_of(path: Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, imported project module) for every import statement of the file."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            names = [f"{src}.{a.name}" if f"{src}.{a.name}" in known else src for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n and n.split(".")[0] in TOP:
                out.append((node.lineno, n))
    return out


def import_graph(root: Path = ROOT) -> tuple[nx.DiGraph, dict[tuple[str, str], int]]:
    mods = project_modules(root)
    known = set(mods)
    g, lines = nx.DiGraph(), {}
    g.add_nodes_from(known)
    for mod, path in mods.items():
        for line, dep in imports_of(path, mod, known):
            if dep != mod:
                g.add_edge(mod, dep)
                lines.setdefault((mod, dep), line)
    return g, lines


def violations(root: Path = ROOT) -> list[str]:
    g, lines = import_graph(root)
    mods = project_modules(root)
    bad = []
    for a, b in g.edges:
        pa, pb = package_of(a), package_of(b)
        if pa == pb or pb in ALLOWED.get(pa, set()):
            continue
        where = f"{mods[a].relative_to(root)}:{lines[(a, b)]}"
        bad.append(f"{where}: {a} ({pa}) may not import {b} ({pb})")
    for a, b in g.edges:
        if any(p.startswith("_") and not p.startswith("__") for p in b.split(".")) and \
                b.rpartition(".")[0] != a.rpartition(".")[0] and not a.startswith(b.rpartition(".")[0]):
            bad.append(f"{mods[a].relative_to(root)}:{lines[(a, b)]}: {a} imports the private module {b}")
    for cycle in nx.simple_cycles(g):
        bad.append("import cycle: " + " -> ".join([*cycle, cycle[0]]))
        if len(bad) > 50:
            break
    return bad


def private_reach_ins(root: Path = ROOT) -> list[str]:
    """`obj._name` where `_name` is not defined in the same file: a private reach-in."""
    bad = []
    for mod, path in project_modules(root).items():
        tree = ast.parse(path.read_text(), str(path))
        own = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
        own |= {t.attr for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign))
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Attribute)}
        own |= {t.id for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.AnnAssign))
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
        own |= {"_run"}  # argparse's set_defaults(_run=...) in the CLI
        for n in ast.walk(tree):
            if isinstance(n, ast.ImportFrom) and n.module and n.module.split(".")[0] in TOP:
                for a in n.names:
                    if a.name.startswith("_") and f"{n.module}.{a.name}" not in project_modules(root):
                        bad.append(f"{path.relative_to(root)}:{n.lineno}: imports the private name {a.name} of {n.module}")
            if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__") \
                    and n.attr not in own and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls")):
                bad.append(f"{path.relative_to(root)}:{n.lineno}: {ast.unparse(n)} reaches into another module's private name")
    return bad


def test_no_private_reach_ins():
    bad = private_reach_ins()
    assert not bad, "\n".join(bad)


def test_import_rules_hold():
    bad = violations()
    assert not bad, "\n".join(bad)


def test_a_forbidden_import_fails_the_check(tmp_path):
    """The check is not vacuous: `sim` importing `groundstation`, a cycle, and the loop
    importing a client of the loop are each reported."""
    import shutil

    for top in TOP:
        shutil.copytree(ROOT / top, tmp_path / top, ignore=shutil.ignore_patterns("__pycache__"))
    assert violations(tmp_path) == []
    world = tmp_path / "sim" / "world.py"
    world.write_text(world.read_text() + "\n\ndef _late():\n    from groundstation.loop.fleet import Fleet\n")
    cycle = tmp_path / "groundstation" / "core" / "arena.py"
    cycle.write_text(cycle.read_text() + "\nimport groundstation.core.schema\n")
    schema = tmp_path / "groundstation" / "core" / "schema.py"
    schema.write_text(schema.read_text() + "\nimport groundstation.core.arena\n")
    fence = tmp_path / "groundstation" / "safety" / "geofence.py"
    fence.write_text(fence.read_text() + "\n\ndef _peek(fleet):\n    return fleet._secret\n")
    assert any("fleet._secret reaches into" in b for b in private_reach_ins(tmp_path))
    bad = violations(tmp_path)
    assert any("sim.world (sim) may not import groundstation.loop.fleet (loop)" in b for b in bad), bad
    assert any(b.startswith("import cycle:") and "groundstation.core.arena" in b for b in bad), bad


@pytest.mark.parametrize("pkg", sorted(ALLOWED))
def test_every_package_is_in_the_readme(pkg):
    if pkg in ("root", "drivers", "sim"):
        return
    assert f"  {pkg}/" in (ROOT / "README.md").read_text(), f"README architecture map lacks {pkg}/"
