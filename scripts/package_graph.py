"""The import graph of ehservo's subpackages, from the source (a few lines of ``ast``).

``python scripts/package_graph.py`` prints the subpackage diagram (Mermaid) that
``docs/architecture.md`` shows; ``--write`` puts it between the markers there.
``tests/test_architecture.py`` uses ``module_graph`` to fail on any import cycle
and on an import against the layer order ``LAYERS``.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "src" / "ehservo"
DOC = Path(__file__).resolve().parent.parent / "docs" / "architecture.md"

#: subpackages from the bottom up: a module may import only from its own layer or below
LAYERS = ("core", "model", "control", "analysis", "sim", "export", "optimize", "identify", "robust", "study", "cli")


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def module_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the ehservo modules it imports (anywhere in the file, lazily or not)."""
    modules = {_module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name and t.startswith("ehservo"):
                    deps.add(t)
        graph[name] = deps
    return graph


def layer(module: str) -> str:
    """The subpackage of ``ehservo.X.Y`` (``X``), or ``""`` for the top-level package."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every import cycle, each once (Tarjan's strongly connected components of size > 1)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports from a higher layer (``a -> b`` where b's subpackage stands above a's)."""
    rank = {name: i for i, name in enumerate(LAYERS)}
    bad = []
    for a, deps in sorted(graph.items()):
        for b in sorted(deps):
            la, lb = layer(a), layer(b)
            if la and lb and la != lb and rank.get(lb, -1) > rank.get(la, -1):
                bad.append(f"{a} -> {b}")
    return bad


def package_edges(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """Subpackage -> subpackage edges."""
    return {(layer(a), layer(b)) for a, deps in graph.items() for b in deps
            if layer(a) and layer(b) and layer(a) != layer(b)}


def mermaid(graph: dict[str, set[str]]) -> str:
    """The subpackage diagram, top layer first."""
    present = [name for name in reversed(LAYERS) if any(layer(m) == name for m in graph)]
    lines = ["```mermaid", "flowchart TD"] + [f"    {n}[{n}/]" for n in present]
    lines += [f"    {a} --> {b}" for a, b in sorted(package_edges(graph),
                                                    key=lambda e: (-LAYERS.index(e[0]), -LAYERS.index(e[1])))]
    return "\n".join(lines + ["```"])


_BEGIN, _END = "<!-- package-graph:begin -->", "<!-- package-graph:end -->"


def main(argv: list[str]) -> int:
    text = mermaid(module_graph())
    if "--write" in argv:
        doc = DOC.read_text(encoding="utf-8")
        head, _, rest = doc.partition(_BEGIN)
        _, _, tail = rest.partition(_END)
        DOC.write_text(f"{head}{_BEGIN}\n{text}\n{_END}{tail}", encoding="utf-8")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
