"""The package's import graph, read with ast from the sources: no cycle, no private name used
across modules, no module importing a layer above its own (README, "Layers")."""
from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "rope_caging"

# lowest first; a module may import its own layer and the ones below (the longest prefix wins)
LAYERS = {
    "rope_caging": 0,  # the package's __init__: the version
    "rope_caging.model": 0,
    "rope_caging.mesh": 1,
    "rope_caging.cage": 2,
    "rope_caging.grasp": 3,
    "rope_caging.pipeline": 4,
    "rope_caging.views": 4,
    "rope_caging.perception": 5,
    "rope_caging.kernels": 5,  # the numba kernels compiled ahead: warm-up plans, cloud steps
    "rope_caging.objects": 6,
    "rope_caging.ros": 7,  # messages and the rosbags typestore (no rclpy)
    "rope_caging.service": 8,
    "rope_caging.ros.node": 9,
    "rope_caging.batch": 9,
    "rope_caging.verify": 9,  # the physics second opinion: reads plans, uses grasp's collider
    "rope_caging.benchmark": 9,
    "rope_caging.cli": 10,
}


def modules(root: Path) -> dict[str, ast.Module]:
    """Dotted name -> parsed source of every module under ``root`` (a package directory)."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
            parts.append("__init__")  # marks a package for relative imports, dropped below
        tree = ast.parse(p.read_text(), str(p))
        tree.is_package = parts[-1] == "__init__"  # type: ignore[attr-defined]
        out[".".join(parts[:-1] if tree.is_package else parts)] = tree
    return out


def _resolve(mod: str, tree: ast.Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if tree.is_package else mod.split(".")[:-1]  # type: ignore[attr-defined]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(mods: dict[str, ast.Module], mod: str) -> list[tuple[str, str | None, str | None, int]]:
    """(module, name or None, local alias, line) of every import of the package in ``mod``, at any
    depth: an import inside a function is a dependency too."""
    root = mod.split(".")[0]
    out = []
    for node in ast.walk(mods[mod]):
        if isinstance(node, ast.Import):
            out += [(a.name, None, a.asname, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(mod, mods[mod], node)
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in mods:  # from a package import a module
                    out.append((sub, None, a.asname or a.name, node.lineno))
                else:
                    out.append((target, a.name, a.asname or a.name, node.lineno))
    return [x for x in out if x[0].split(".")[0] == root]


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(mods: dict[str, ast.Module]) -> list[str]:
    """Private names of one module imported or read (``mod._x``) by another."""
    bad = []
    for m in mods:
        aliases = {}
        for t, n, alias, line in imports(mods, m):
            if n is None:
                if alias:
                    aliases[alias] = t
            elif _private(n) and t != m:
                bad.append(f"{m}:{line} imports {t}.{n}")
        for node in ast.walk(mods[m]):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and _private(node.attr)):
                bad.append(f"{m}:{node.lineno} reads {aliases[node.value.id]}.{node.attr}")
    return bad


def layer(mod: str) -> int:
    best = max((k for k in LAYERS if mod == k or mod.startswith(k + ".")), key=len, default=None)
    assert best is not None, f"{mod} is in no layer of LAYERS: add it there and to the README"
    return LAYERS[best]


def upward(mods: dict[str, ast.Module]) -> list[str]:
    return [f"{m} (layer {layer(m)}):{line} imports {t} (layer {layer(t)})"
            for m in mods for t, _, _, line in imports(mods, m) if layer(t) > layer(m)]


def find_cycle(mods: dict[str, ast.Module]) -> list[str] | None:
    """One cycle of explicit imports between modules, or None."""
    graph = {m: sorted({t for t, _, _, _ in imports(mods, m) if t in mods and t != m})
             for m in mods}
    state: dict[str, int] = {}
    for start in sorted(graph):
        if start in state:
            continue
        path, todo = [start], [iter(graph[start])]
        state[start] = 1
        while todo:
            nxt = next(todo[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                todo.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                todo.append(iter(graph[nxt]))
    return None


MODS = modules(PKG)


def test_the_walk_sees_the_whole_package():
    assert {"rope_caging.mesh.surface", "rope_caging.cage.linking", "rope_caging.ros.node",
            "rope_caging.cli"} <= set(MODS)
    missing = [f"{m}:{line} imports {t}" for m in MODS for t, _, _, line in imports(MODS, m)
               if t not in MODS]
    assert not missing, missing


def test_no_import_cycle():
    cycle = find_cycle(MODS)
    assert cycle is None, " -> ".join(cycle)


def test_no_private_name_is_used_across_modules():
    bad = private_uses(MODS)
    assert not bad, bad


def test_no_module_imports_a_layer_above_its_own():
    bad = upward(MODS)
    assert not bad, bad


def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, ast.Module]:
    root = tmp_path / "rope_caging"
    for name, text in {"__init__.py": "", "mesh/__init__.py": "", "cage/__init__.py": "",
                       **files}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return modules(root)


def test_the_checks_see_planted_faults(tmp_path):
    mods = _package(tmp_path, {
        "mesh/a.py": "from . import b as bee\nbee._hidden()\nfrom ..cage.c import f\n",
        "mesh/b.py": "def _hidden(): ...\nfrom .a import _y\n",
        "cage/c.py": "def f(): from ..mesh.b import _hidden\n"})
    cycle = find_cycle(mods)
    assert cycle[0] == cycle[-1] and {"rope_caging.mesh.a", "rope_caging.mesh.b"} <= set(cycle)
    assert sorted(private_uses(mods)) == ["rope_caging.cage.c:1 imports rope_caging.mesh.b._hidden",
                                          "rope_caging.mesh.a:2 reads rope_caging.mesh.b._hidden",
                                          "rope_caging.mesh.b:2 imports rope_caging.mesh.a._y"]
    assert upward(mods) == ["rope_caging.mesh.a (layer 1):3 imports rope_caging.cage.c (layer 2)"]
    assert find_cycle(_package(tmp_path / "ok", {"mesh/a.py": "from . import b\n",
                                                 "mesh/b.py": "x = 1\n"})) is None


def test_no_module_attaches_state_with_object_setattr():
    """Derived structure lives in the class that owns it (cached properties, Surface.cached);
    ``object.__setattr__`` only sets a frozen dataclass's own field in its ``__post_init__``."""
    bad = []
    for m, tree in MODS.items():
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or fn.name == "__post_init__":
                continue
            for node in ast.walk(fn):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr == "__setattr__" and isinstance(node.func.value, ast.Name)
                        and node.func.value.id == "object"):
                    bad.append(f"{m}:{node.lineno} in {fn.name}")
    assert not bad, bad


def test_the_readme_map_matches_the_tree():
    """Every subpackage and top-level module is in the README's Layers table, and every module
    a row names exists in that row's package."""
    text = (PKG.parent / "README.md").read_text()
    table = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    first = {}
    for row in rows:
        cells = row.split("|")
        for name in re.findall(r"`([a-z_]+(?:/|\.py))`", cells[1]):
            first[name] = cells[2]
    packages = {p.name + "/" for p in PKG.iterdir() if (p / "__init__.py").exists()}
    top = {p.name for p in PKG.glob("*.py") if p.name != "__init__.py"}
    assert packages | top == set(first), (sorted(packages | top), sorted(first))
    for name, job in first.items():
        if name.endswith("/"):
            for mod in re.findall(r"`([a-z_]+\.py)`", job):
                assert (PKG / name / mod).exists() or (PKG / mod).exists(), f"{name}{mod}"
