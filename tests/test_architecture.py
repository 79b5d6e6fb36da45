"""The layers of docs/architecture.md: every import of a flexgrasp module points down.

Each package (or top-level module) sits on one layer; a module may import modules of its own
package and of any lower layer, never of its own layer's other packages or of a higher one.
Imports inside functions and under ``TYPE_CHECKING`` count the same as those at the top.
"""

import ast
from pathlib import Path

import flexgrasp

#: bottom to top; the names are the first component below ``flexgrasp``
LAYERS = [
    ["errors", "version", "openmp"],
    ["config", "safe_files", "pool"],
    ["data", "geometry"],
    ["models"],
    ["priors", "scene", "metrics", "physics", "posture"],
    ["viz", "benchmark"],
    ["result"],
    ["search"],
    ["evaluate", "train", "viewer", "batch"],
    ["cli", "__init__"],
]
ROOT = Path(flexgrasp.__file__).parent


def _unit(module: str) -> str:
    """flexgrasp.search.flex -> search; flexgrasp -> __init__."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _layer(unit: str) -> int:
    for i, names in enumerate(LAYERS):
        if unit in names:
            return i
    raise AssertionError(f"flexgrasp.{unit} is on no layer: add it to docs/architecture.md")


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return [(line, m) for line, m in found if m == "flexgrasp" or m.startswith("flexgrasp.")]


def upward_imports(root: Path = ROOT) -> list[str]:
    """'file:line: a -> b' for every import that does not point down."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        here = _unit(_module_name(path, root))
        for line, target in _imports(path):
            there = _unit(target)
            if there == here:
                continue
            if target == "flexgrasp" and here != "__init__":
                bad.append(f"{path.relative_to(root)}:{line}: imports the package facade")
            elif _layer(there) >= _layer(here):
                bad.append(f"{path.relative_to(root)}:{line}: {here} -> {there}")
    return bad


def test_every_package_is_on_a_layer():
    for path in ROOT.iterdir():
        if path.suffix == ".py" or (path / "__init__.py").is_file():
            _layer(path.stem)


def test_imports_point_down_the_layers():
    assert upward_imports() == []


def test_the_check_finds_an_upward_import(tmp_path):
    pkg = tmp_path / "flexgrasp"
    (pkg / "geometry").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "geometry" / "__init__.py").write_text("from flexgrasp.search import grasp\n")
    (pkg / "geometry" / "sdf.py").write_text(
        "def f():\n    from flexgrasp.viz.render import draw_meshes\n"
        "from flexgrasp.geometry import sampling\nfrom flexgrasp.errors import MeshError\n"
    )
    assert upward_imports(pkg) == [
        "geometry/__init__.py:1: geometry -> search",
        "geometry/sdf.py:2: geometry -> viz",
    ]
