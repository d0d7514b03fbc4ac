"""No import cycle inside ``src/scannav`` (issue 16), found by walking every module's imports with ``ast``.

Every ``import`` and ``from ... import`` counts, at module level or inside a
function (a lazy import that closes a loop is still a loop between the two
modules' responsibilities), relative ones resolved against the importing
module. ``from pkg import name`` is an edge to ``pkg.name`` when that is a
module of the package, else to ``pkg``. Imports of other distributions are
ignored. The walker is tested on a deliberate cycle first, so it can fail.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def module_names(root: Path, package: str) -> dict[str, Path]:
    """Dotted name -> file of every module of ``package`` under ``root`` (a package is its ``__init__``)."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """``name`` or its longest prefix that is a module of the package (None: not ours)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Modules of the package that ``module`` (file ``path``) imports anywhere in its body."""
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = module.split(".") if is_pkg else module.split(".")[:-1]
                base_parts = base_parts[:len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        out.update(t for t in (_resolve(t, modules) for t in targets) if t is not None and t != module)
    return out


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the package's modules it imports."""
    modules = module_names(root, package)
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_walker_finds_a_deliberate_cycle(tmp_path):
    # pkg.a -> pkg.sub.b (absolute, module level) -> pkg.sub.c (relative) -> pkg.a (lazy, two levels up);
    # pkg.d only imports into the loop, and numpy is not ours.
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "import numpy\nfrom pkg.sub import b\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/b.py": "from .c import f\n",
        "pkg/sub/c.py": "def f():\n    from .. import a\n    return a\n",
        "pkg/d.py": "from .sub.b import f\nimport pkg.a\n",
    })
    graph = import_graph(tmp_path, "pkg")
    assert graph["pkg.a"] == {"pkg.sub.b"}
    assert graph["pkg.sub.c"] == {"pkg.a"}
    assert graph["pkg.d"] == {"pkg.sub.b", "pkg.a"}
    assert find_cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.sub.c"]]


def test_the_walker_passes_a_package_without_cycles(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "from .a import x\n",
        "pkg/a.py": "x = 1\n",
        "pkg/b.py": "from . import a\nfrom pkg import x\n",
    })
    graph = import_graph(tmp_path, "pkg")
    assert graph == {"pkg": {"pkg.a"}, "pkg.a": set(), "pkg.b": {"pkg.a", "pkg"}}
    assert find_cycles(graph) == []


def test_scannav_has_no_import_cycle():
    graph = import_graph(SRC, "scannav")
    assert len(graph) > 50 and "scannav.cli" in graph
    cycles = find_cycles(graph)
    detail = "\n".join(" <-> ".join(c) + ": " + "; ".join(f"{m} imports {sorted(graph[m] & set(c))}" for m in c)
                       for c in cycles)
    assert not cycles, f"import cycles in src/scannav:\n{detail}"


def test_the_package_root_holds_only_cross_cutting_modules():
    """The commands live in scannav/cli/, the reproduction pipeline in scannav/reproduce/ (issue 16); a new
    root module must be needed by several layers, and then is added here."""
    assert sorted(p.stem for p in (SRC / "scannav").glob("*.py")) == [
        "__init__", "__main__", "benchinfo", "config", "configio", "runs", "threads"]
