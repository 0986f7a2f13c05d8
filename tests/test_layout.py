"""The package layout: no import cycles, and lower layers never import the stages above them.

Every module under ``pipeline/`` is parsed (nothing is imported) and each ``import`` and
``from ... import`` naming a ``pipeline`` module is an arrow, wherever it stands: at the top,
inside a function, or under ``TYPE_CHECKING``. ``from pipeline.x import y`` points at the module
``pipeline.x.y`` where that is a module, else at ``pipeline.x``. Cycles are looked for among the
arrows that run (an import under ``if TYPE_CHECKING:`` only names a type for an annotation); the
layers hold for every arrow.

Layers, bottom up:

- the bottom: ``BOTTOM`` (directions, jit, seeds, errors, imaging) imports only itself: the
  direction and block math sits under the renderer, never above it;
- shared code: ``LOWER`` (the bottom, storage, render, scenes, manifest, runner, networks)
  imports only shared code;
- the adaptive sampler (``adaptive``, Algorithm 2 and its inputs, which the training of the
  Q-network, the evaluation and ours all run) imports shared code and the groundtruth stage by
  its published names, never a training stage or what runs it;
- the stages: ``STAGES`` each import shared code, and another stage only by the names its
  package publishes (``pipeline.<stage>`` itself, never ``pipeline.<stage>.<module>``);
- the tools over the stages: the benchmarks (``TOOLS``) measure stage code and may import it;
  the command line and the stage graph (``pipeline.cli``, ``pipeline.stages``, ...) are on top.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pipeline"

BOTTOM = ("directions", "jit", "seeds", "errors", "imaging", "memory")
LOWER = BOTTOM + ("storage", "render", "scenes", "manifest", "runner", "networks")
SAMPLER = ("adaptive",)
STAGES = ("scenegen", "groundtruth", "train_r", "train_q", "eval", "ours")
TOOLS = ("bench",)


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING",
                                                                   "typing.TYPE_CHECKING"):
            out.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return out


def _imports(module: str, path: Path, runtime_only: bool) -> Iterator[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    typing_only = _type_checking_only(tree) if runtime_only else set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in MODULES else source
                       for a in node.names]
        else:
            continue
        for t in targets:
            if t == "pipeline" or t.startswith("pipeline."):
                r = _resolve(t)
                if r is not None and r != module:
                    yield r


GRAPH = {m: sorted(set(_imports(m, p, False))) for m, p in MODULES.items()}
RUNTIME = {m: sorted(set(_imports(m, p, True))) for m, p in MODULES.items()}


def _top(module: str) -> str:
    """The first-level name under ``pipeline`` ("" for the package itself)."""
    return module.split(".")[1] if "." in module else ""


def _cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, []):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_the_package():
    assert len(MODULES) > 50
    assert "pipeline.render.tracer" in GRAPH["pipeline.eval.pilot"]  # a top-level import
    assert "pipeline.render.firsthit" in GRAPH["pipeline.eval.context"]  # inside a function
    voxels, tree = "pipeline.render.guided.sdtree.voxels", "pipeline.render.guided.sdtree.tree"
    assert tree in GRAPH[voxels] and tree not in RUNTIME[voxels]  # under TYPE_CHECKING only


def test_no_import_cycles():
    assert _cycles(RUNTIME) == []


def test_shared_code_does_not_import_stages_or_tools():
    bad = [(m, t) for m, ts in GRAPH.items() if _top(m) in LOWER
           for t in ts if _top(t) in STAGES + TOOLS]
    assert bad == []


def test_direction_math_sits_under_the_renderer():
    bad = [(m, t) for m, ts in GRAPH.items() if _top(m) in BOTTOM
           for t in ts if _top(t) not in BOTTOM]
    assert bad == []


def test_the_sampler_imports_no_training_stage():
    """Rendering runs Algorithm 2: it reads a groundtruth crop's published form, never train_r's
    or train_q's code, the evaluation or the tools."""
    seen = [m for m in GRAPH if _top(m) in SAMPLER]
    assert "pipeline.adaptive.tiles" in seen and "pipeline.adaptive.film" in seen
    bad = [(m, t) for m in seen for t in GRAPH[m]
           if _top(t) not in LOWER + SAMPLER and t != "pipeline.groundtruth"]
    assert bad == []


def test_stages_import_other_stages_only_by_their_published_names():
    bad = [(m, t) for m, ts in GRAPH.items() if _top(m) in STAGES
           for t in ts if _top(t) in STAGES and _top(t) != _top(m)
           and t != f"pipeline.{_top(t)}"]
    assert bad == []
    assert [(m, t) for m, ts in GRAPH.items() if _top(m) in STAGES
            for t in ts if _top(t) in TOOLS] == []


def test_guided_rendering_stands_without_the_evaluation():
    """What a guide drives is rendering: the evaluation and a learned method both use it."""
    guided = [m for m in GRAPH if m.startswith("pipeline.render.guided")]
    assert "pipeline.render.guided.integrator" in guided
    assert all(_top(t) not in STAGES for m in guided for t in GRAPH[m])
