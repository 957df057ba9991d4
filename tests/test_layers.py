"""The package's layers: imports point down only, and no two modules import each other (even lazily)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "paint_rl"

#: Lowest first; a module may import its own layer and the ones before it (docs/architecture.md).
LAYERS = ("render", "envs", "learn", "train", "painter", "eval", "cli")


def modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports_of(path: Path, known: dict[str, Path], top_level_only: bool = False) -> set[str]:
    """The ``paint_rl`` modules that ``path`` imports, wherever the import statement stands."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("paint_rl"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("paint_rl"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in known else node.module)
    return {m for m in found if m in known}


def layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def test_every_module_belongs_to_a_layer():
    stray = [
        m for m in modules() if m != "paint_rl" and layer(m) is None and not m.startswith("paint_rl.conf")
    ]
    assert not stray, f"modules outside the layers {LAYERS}: {stray}"


def test_no_module_imports_a_higher_layer():
    known = modules()
    bad = []
    for name, path in known.items():
        own = layer(name)
        if own is None:
            continue
        for dep in imports_of(path, known):
            dep_layer = layer(dep)
            if dep_layer is not None and dep_layer > own:
                bad.append(f"{name} ({LAYERS[own]}) imports {dep} ({LAYERS[dep_layer]})")
    assert not bad, "\n".join(bad)


def test_the_package_root_stays_light():
    """``import paint_rl`` loads only the Gymnasium registration; everything else on first use."""
    known = modules()
    assert imports_of(known["paint_rl"], known, top_level_only=True) <= {"paint_rl.envs.registration"}


def test_the_default_painter_does_not_import_the_learning_stack():
    """The whole-image greedy painter (``paint-rl paint``'s default) needs torch, NumPy and Pillow
    only: tensordict (whose import loads ``torch._dynamo``, about 2.5 s on a 2-core CPU), TorchRL,
    OmegaConf and the learning layers load only when a policy agent asks for them."""
    code = (
        "import sys, paint_rl.cli.paint, paint_rl.painter.painter, paint_rl.painter.agents; "
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('tensordict', 'torchrl', 'omegaconf', 'hydra') or m.startswith(('paint_rl.learn', 'paint_rl.train')))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == []


def test_no_import_circles():
    known = modules()
    graph = {name: imports_of(path, known) - {name} for name, path in known.items()}
    # a package's __init__ importing its own modules is not a circle with them
    graph = {n: {d for d in deps if not n.startswith(d + ".")} for n, deps in graph.items()}
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"
