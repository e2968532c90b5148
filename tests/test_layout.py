"""The package layout and its dependency walls, checked on the AST import graph.

Every ``magcarrier/**/*.py`` is parsed with :mod:`ast`; every import is collected —
module top, lazy imports inside functions and ``if TYPE_CHECKING:`` blocks alike —
and ``magcarrier.*`` targets are resolved to their layer (the first folder under
``magcarrier/``). The walls are those of the project brief:

* the shared base modules (``validation``, ``paper``, ``artifacts``, ``resources``,
  ``cores``) import no layer;
* ``physics`` imports nothing of planning, control, vision or rig;
* ``planning`` imports physics at most;
* ``control`` never imports vision or rig;
* ``vision`` never imports control or rig;
* nothing outside ``rig/`` and ``cli/`` imports ``rig/``, except ``experiments/``;
* ``experiments`` never imports ``reporting`` (an experiment computes; its report section in
  ``reporting/sections/`` presents it and may import it);
* ``plotting`` imports no experiment and no rig module;
* the rooms of ``rig/`` import one way, ``link`` → ``run`` → ``calibration`` → ``boards``
  (a room imports only itself and earlier rooms, never the public face ``rig/__init__``);
* no import cycle anywhere in the package.

A violation fails naming ``file:line``, the import as written and the wall it breaks; a
cycle fails naming its modules ``a -> b -> a`` and the ``file:line`` of each import on it.
"""

from __future__ import annotations

import ast
import functools
import importlib
import json
import subprocess
import sys
import types
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "magcarrier"

#: Top-level modules shared by every layer; they import no layer themselves.
BASE = frozenset({"validation", "paper", "artifacts", "resources", "exceptions", "lazy", "cores"})
#: The layer folders.
LAYERS = frozenset(
    {
        "physics",
        "planning",
        "control",
        "vision",
        "rig",
        "experiments",
        "plotting",
        "reporting",
        "cli",
        "sweep",
        "analysis",
    }
)
#: Files allowed flat at the top of the package besides the base modules.
TOP_FILES = frozenset({"__init__", "__main__"})

#: layer → (forbidden layers, why). ``BASE`` files forbid every layer.
WALLS: dict[str, tuple[frozenset[str], str]] = {
    "physics": (
        frozenset({"planning", "control", "vision", "rig"}),
        "physics imports nothing of planning/control/vision/rig",
    ),
    "planning": (
        frozenset({"control", "vision", "rig"}),
        "planning imports physics at most",
    ),
    "control": (frozenset({"vision", "rig"}), "control never imports vision or rig"),
    "vision": (frozenset({"control", "rig"}), "vision never imports control or rig"),
    "plotting": (
        frozenset({"experiments", "rig"}),
        "plotting imports no experiment or rig module",
    ),
    "experiments": (
        frozenset({"reporting"}),
        "experiments compute and never import reporting (reporting/sections present them)",
    ),
    "reporting": (frozenset({"rig"}), "nothing outside rig/, cli/, experiments/ imports rig/"),
    "sweep": (
        frozenset({"vision", "rig", "experiments", "plotting"}),
        "sweep runs simulations (physics, planning, control) and imports no experiment",
    ),
    "analysis": (
        frozenset({"experiments", "plotting", "reporting", "rig", "cli"}),
        "analysis (shared statistics and records) imports no study, plot, report or rig module",
    ),
}
#: Layers that may import ``rig``.
RIG_USERS = frozenset({"rig", "cli", "experiments"})
#: The rooms of ``rig/`` in their import order: a room imports only itself and earlier ones.
RIG_ROOMS = ("link", "run", "calibration", "boards")


@dataclass(frozen=True)
class Import:
    """One ``magcarrier`` import found in a file."""

    file: Path
    line: int
    target: str  # dotted module (or module.name) imported
    text: str  # the statement as written

    @property
    def where(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"


def module_name(path: Path) -> str:
    """Dotted module name of a file under ``magcarrier/``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def top_level_lazy_names() -> dict[str, str]:
    """``magcarrier.__init__._LAZY`` read from the AST (name → defining module)."""
    tree = ast.parse((PKG / "__init__.py").read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
        if isinstance(target, ast.Name) and target.id == "_LAZY":
            return ast.literal_eval(node.value)
    return {}


def _segment(lines: list[bytes], node: ast.stmt) -> str:
    """The source of ``node`` from the file's lines (as bytes: AST columns count UTF-8 bytes).

    :func:`ast.get_source_segment` splits the whole file again on every call, which made
    the scan of a thousand imports take seconds.
    """
    first, last = node.lineno - 1, (node.end_lineno or node.lineno) - 1
    end = node.end_col_offset
    if first == last:
        return lines[first][node.col_offset : end].decode()
    return b"".join(
        [lines[first][node.col_offset :], *lines[first + 1 : last], lines[last][:end]]
    ).decode()


def imports_of(path: Path) -> list[Import]:
    """Every ``magcarrier.*`` import in ``path``, anywhere in the file."""
    # parsed once per file version and package root: the walls, the cycles and the rig
    # rooms all scan the whole package
    return list(_scan(path, ROOT, path.stat().st_mtime_ns))


@functools.cache
def _scan(path: Path, root: Path, mtime_ns: int) -> tuple[Import, ...]:
    """:func:`imports_of` of ``path`` under ``root`` (the arguments are the cache key)."""
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    lines = source.encode().splitlines(keepends=True)
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found: list[Import] = []
    for node in ast.walk(tree):  # walks function bodies and TYPE_CHECKING blocks too
        if not isinstance(node, ast.Import | ast.ImportFrom):
            continue
        text = " ".join(_segment(lines, node).split())
        if isinstance(node, ast.Import):
            found += [
                Import(path, node.lineno, a.name, text)
                for a in node.names
                if a.name.split(".")[0] == "magcarrier"
            ]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "magcarrier":
                continue
            found += [Import(path, node.lineno, f"{mod}.{a.name}", text) for a in node.names]
    return tuple(found)


def layer_of_target(target: str, lazy: dict[str, str]) -> str:
    """Layer of an imported dotted name; ``"base"`` for the base modules and the root."""
    parts = target.split(".")[1:]
    if not parts:
        return "base"
    head = parts[0]
    if head in LAYERS:
        return head
    if head in lazy:  # ``from magcarrier import Scene``: the layer Scene lives in
        return layer_of_target(lazy[head], lazy)
    return "base"  # validation, paper, artifacts, resources, cores, __version__


def layer_of_file(path: Path) -> str:
    """``"base"``, ``"root"`` (the package ``__init__``/``__main__``) or the layer folder."""
    rel = path.relative_to(PKG).parts
    if len(rel) == 1:
        return "base" if Path(rel[0]).stem in BASE else "root"
    return rel[0]


def source_files() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if "_data" not in p.parts)


def violations() -> list[str]:
    """Every wall broken in the tree, one line each."""
    lazy = top_level_lazy_names()
    out: list[str] = []
    for path in source_files():
        layer = layer_of_file(path)
        for imp in imports_of(path):
            target = layer_of_target(imp.target, lazy)
            if target == layer or target == "base":
                continue
            if layer == "base":
                why = "the shared base modules import no layer"
            elif target == "rig" and layer not in RIG_USERS:
                why = "nothing outside rig/ and cli/ (and experiments/) imports rig/"
            elif layer in WALLS and target in WALLS[layer][0]:
                why = WALLS[layer][1]
            else:
                continue
            out.append(f"{imp.where}: {layer} -> {target}: `{imp.text}` ({why})")
    return out


Graph = dict[str, dict[str, list[Import]]]


def resolve(target: str, modules: Iterable[str]) -> str:
    """The module an imported dotted name loads: ``magcarrier.x.name`` when that is a module
    (``from magcarrier.x import name`` of a submodule), else ``magcarrier.x``."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target


def module_graph() -> Graph:
    """Module → imported module → the imports that make that edge, for every file.

    Only the module named is an edge: the parent packages that importing ``a.b.c`` also
    runs (``a/__init__``, ``a/b/__init__``) are not, since a parent imports its children
    only where it says so, and then that import is an edge of its own.
    """
    files = {module_name(p): p for p in source_files()}
    graph: Graph = {m: {} for m in files}
    for m, path in files.items():
        for imp in imports_of(path):
            target = resolve(imp.target, files)
            if target and target != m:
                graph[m].setdefault(target, []).append(imp)
    return graph


def strongly_connected(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one node, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # recursion depth <= number of modules (a few hundred)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:  # v is the root of a component: pop it off the stack
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def shortest_cycle(graph: Mapping[str, Iterable[str]], component: list[str]) -> list[str]:
    """A shortest cycle through ``component[0]`` inside its component, ``[a, b, …, a]``."""
    start, members = component[0], set(component)
    parent: dict[str, str | None] = {start: None}
    queue = deque([start])
    while queue:  # breadth first, so the first way back to start is a shortest one
        v = queue.popleft()
        for w in sorted(graph.get(v, ())):
            if w == start:
                path = [v]
                while (up := parent[path[-1]]) is not None:
                    path.append(up)
                return [*reversed(path), start]
            if w in members and w not in parent:
                parent[w] = v
                queue.append(w)
    raise ValueError(f"{component} is not a strongly connected component")


def cycles(graph: Graph | None = None) -> list[str]:
    """Every import cycle, one entry per knot: ``a -> b -> a`` and the imports on it."""
    graph = module_graph() if graph is None else graph
    out = []
    for comp in strongly_connected(graph):
        cycle = shortest_cycle(graph, comp)
        lines = [" -> ".join(cycle)]
        for a, b in pairwise(cycle):
            # one line per statement, though each name it imports is an Import of its own
            lines += dict.fromkeys(f"    {imp.where}: `{imp.text}`" for imp in graph[a][b])
        if len(comp) > len(cycle) - 1:
            lines.append(f"    (one cycle of a knot of {len(comp)} modules: {', '.join(comp)})")
        out.append("\n".join(lines))
    return out


def rig_room_violations(graph: Graph | None = None) -> list[str]:
    """Imports of ``rig/`` against the room order :data:`RIG_ROOMS`, one line each."""
    graph = module_graph() if graph is None else graph
    order = {room: k for k, room in enumerate(RIG_ROOMS)}

    def room(module: str) -> str | None:  # "" for the face magcarrier.rig, None outside rig
        parts = module.split(".")
        return None if parts[:2] != ["magcarrier", "rig"] else ".".join(parts[2:3])

    out = []
    for m, edges in sorted(graph.items()):
        a = room(m)
        if not a:
            continue
        if a not in order:
            out.append(f"{m}: a module of rig/ outside its rooms {', '.join(RIG_ROOMS)}")
            continue
        for target, imps in sorted(edges.items()):
            b = room(target)
            if b is None or b == a or (b in order and order[b] < order[a]):
                continue
            why = (
                "a room imports the modules of earlier rooms, not the public face rig/__init__"
                if b == ""
                else f"rig rooms import one way, {' -> '.join(RIG_ROOMS)}"
            )
            out += [
                f"{i.where}: rig.{a} -> rig.{b or '__init__'}: `{i.text}` ({why})" for i in imps
            ]
    return out


# --- the checker itself ----------------------------------------------------------------


def test_checker_sees_lazy_type_checking_and_relative_imports(tmp_path, monkeypatch):
    fake = tmp_path / "magcarrier"
    (fake / "physics").mkdir(parents=True)
    (fake / "__init__.py").write_text('_LAZY = {"Scene": "magcarrier.planning.scene"}\n')
    (fake / "physics" / "__init__.py").write_text("")
    bad = fake / "physics" / "bad.py"
    bad.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from magcarrier.vision.detect import Detection\n"
        "def f():\n"
        "    import magcarrier.rig.link.link\n"
        "    from ..control import simulator\n"
        "    from magcarrier import Scene\n"
        "    from magcarrier.physics import coil\n"
        "    from magcarrier.validation import require\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PKG", fake)
    found = violations()
    lines = sorted(int(v.split(":")[1]) for v in found)
    assert lines == [3, 5, 6, 7], found
    assert "magcarrier/physics/bad.py:3: physics -> vision" in found[0]
    assert all("physics imports nothing" in v or "rig/" in v for v in found)


def _fake_tree(tmp_path, monkeypatch, files: dict[str, str]) -> None:
    """Point the checker at a package ``magcarrier`` made of ``files`` (path → source)."""
    fake = tmp_path / "magcarrier"
    for rel, text in {"__init__.py": "", **files}.items():
        (fake / rel).parent.mkdir(parents=True, exist_ok=True)
        (fake / rel).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PKG", fake)


def test_cycle_checker_sees_lazy_type_checking_and_relative_imports(tmp_path, monkeypatch):
    _fake_tree(
        tmp_path,
        monkeypatch,
        {
            # a/__init__ imports a.b, and c imports a.b back: the parent a is no edge of c's,
            # so a stays out of the knot a.b <-> c
            "a/__init__.py": "from magcarrier.a.b import thing\n",
            "a/b.py": "thing = 1\n\ndef f():\n    from magcarrier import c\n",
            "c.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n"
                "    from magcarrier.a.b import thing\n"
            ),
            "d/__init__.py": "",
            "d/e.py": "from . import f\n",  # a module imported from its package
            "d/f.py": "from .e import name\n",  # a name: the edge is to d.e
            "g.py": "import magcarrier.a.b\nimport magcarrier.d.f\n",  # no way back to g
        },
    )
    graph = module_graph()
    assert set(graph["magcarrier.g"]) == {"magcarrier.a.b", "magcarrier.d.f"}
    assert strongly_connected(graph) == [
        ["magcarrier.a.b", "magcarrier.c"],
        ["magcarrier.d.e", "magcarrier.d.f"],
    ]
    found = cycles(graph)
    assert found[0].splitlines() == [
        "magcarrier.a.b -> magcarrier.c -> magcarrier.a.b",
        "    magcarrier/a/b.py:4: `from magcarrier import c`",
        "    magcarrier/c.py:3: `from magcarrier.a.b import thing`",
    ]
    assert found[1].splitlines()[0] == "magcarrier.d.e -> magcarrier.d.f -> magcarrier.d.e"


def test_shortest_cycle_of_a_larger_knot():
    graph = {"a": {"b"}, "b": {"c", "a"}, "c": {"a", "d"}, "d": set()}
    assert strongly_connected(graph) == [["a", "b", "c"]]
    assert shortest_cycle(graph, ["a", "b", "c"]) == ["a", "b", "a"]
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_rig_room_checker(tmp_path, monkeypatch):
    _fake_tree(
        tmp_path,
        monkeypatch,
        {
            "rig/__init__.py": "from magcarrier.rig.boards.z import Z\n",  # the face: any room
            "rig/link/__init__.py": "",
            "rig/link/x.py": "def f():\n    from magcarrier.rig.run import y\n",  # later room
            "rig/run/__init__.py": "",
            "rig/run/y.py": "from magcarrier.rig.link import x\n",  # earlier room: fine
            "rig/boards/__init__.py": "",
            "rig/boards/z.py": "from magcarrier.rig import load\nZ = 1\n",  # through the face
            "rig/stray.py": "",
        },
    )
    found = rig_room_violations()
    assert len(found) == 3, found
    assert found[0].startswith("magcarrier/rig/boards/z.py:1: rig.boards -> rig.__init__")
    assert found[1].startswith("magcarrier/rig/link/x.py:2: rig.link -> rig.run")
    assert found[2].startswith("magcarrier.rig.stray: a module of rig/ outside its rooms")


# --- the walls -------------------------------------------------------------------------


def test_dependency_walls():
    n_imports = sum(len(imports_of(p)) for p in source_files())
    assert n_imports > 200, f"only {n_imports} magcarrier imports found: is the scan broken?"
    found = violations()
    assert not found, "dependency walls broken:\n  " + "\n  ".join(found)


def test_no_import_cycles():
    """No two modules import each other, directly or round a longer loop, at any level."""
    found = cycles()
    if found:
        pytest.fail(f"{len(found)} import cycle(s):\n" + "\n".join(found), pytrace=False)


def test_rig_rooms_import_one_way():
    found = rig_room_violations()
    assert not found, "rig room order broken:\n  " + "\n  ".join(found)


def test_importing_magcarrier_loads_no_layer():
    """``import magcarrier`` stays cheap and never loads ``rig`` (the everyday names are lazy)."""
    code = (
        "import json, sys, magcarrier\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('magcarrier'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == ["magcarrier", "magcarrier.lazy"]


# --- structure ---------------------------------------------------------------------------


def test_no_module_left_flat_at_the_top():
    flat = sorted(p.stem for p in PKG.glob("*.py") if p.stem not in BASE | TOP_FILES)
    assert not flat, f"modules at the top of magcarrier/ that belong in a layer folder: {flat}"


def test_every_folder_is_a_known_layer():
    folders = sorted(
        p.name for p in PKG.iterdir() if p.is_dir() and not p.name.startswith(("_", "."))
    )
    unknown = [f for f in folders if f not in LAYERS]
    assert not unknown, f"folders under magcarrier/ that are not layers: {unknown}"
    missing = [f for f in LAYERS if not (PKG / f / "__init__.py").is_file()]
    assert not missing, f"layer folders without __init__.py: {missing}"


def notebook_code_lines(path: Path) -> int:
    """Non-blank, non-comment code lines of a notebook (all code cells)."""
    cells = json.loads(path.read_text())["cells"]
    n = 0
    for cell in cells:
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"])
        n += sum(1 for s in source.splitlines() if s.strip() and not s.strip().startswith("#"))
    return n


NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_thin(path):
    n = notebook_code_lines(path)
    assert n < 30, f"{path.relative_to(ROOT)} has {n} code lines (limit: fewer than 30)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_has_parameters_and_no_logic(path):
    """A ``parameters`` cell, then calls: no loops, functions or classes of its own."""
    cells = [c for c in json.loads(path.read_text())["cells"] if c["cell_type"] == "code"]
    tagged = [c for c in cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{path.relative_to(ROOT)}: {len(tagged)} cells tagged parameters"
    logic = (ast.For, ast.While, ast.FunctionDef, ast.ClassDef, ast.ListComp, ast.DictComp)
    for c in cells:
        tree = ast.parse("".join(c["source"]))
        found = [type(n).__name__ for n in ast.walk(tree) if isinstance(n, logic)]
        assert not found, (
            f"{path.relative_to(ROOT)}: notebook logic {found}; move it to the library"
        )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_papermill_reads_every_parameter(path):
    """papermill's own reading of the ``parameters`` cell (what ``papermill --help-notebook``
    lists and what it checks passed parameters against) finds every name the cell assigns:
    it skips a line with a second ``=``, even in a comment."""
    from papermill.translators import PythonTranslator

    cell = next(
        c
        for c in json.loads(path.read_text())["cells"]
        if "parameters" in c.get("metadata", {}).get("tags", [])
    )
    cell = {**cell, "source": "".join(cell["source"])}
    tree = ast.parse(cell["source"])
    assigned = [t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets]
    assigned += [n.target.id for n in tree.body if isinstance(n, ast.AnnAssign)]
    read = [p.name for p in PythonTranslator.inspect(cell)]
    assert read == assigned, f"{path.relative_to(ROOT)}: papermill reads {read}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_stored_without_outputs(path):
    cells = json.loads(path.read_text())["cells"]
    with_output = [i for i, c in enumerate(cells) if c["cell_type"] == "code" and c.get("outputs")]
    assert not with_output, f"{path.relative_to(ROOT)}: code cells {with_output} carry outputs"


# --- the curated public API ----------------------------------------------------------------

EVERYDAY = {
    "Coil": "magcarrier.physics.coil",
    "CoilArray": "magcarrier.physics.coil_array",
    "Particle": "magcarrier.physics.particle",
    "Scene": "magcarrier.planning.scene",
    "plan": "magcarrier.planning.apf",
    "Trajectory": "magcarrier.planning.trajectory",
    "PID": "magcarrier.control.controllers",
    "NPID": "magcarrier.control.controllers",
    "ANPID": "magcarrier.control.controllers",
    "System": "magcarrier.control.simulator",
    "simulate": "magcarrier.control.simulator",
    "detect": "magcarrier.vision.detect",
    "Tracker": "magcarrier.vision.tracker",
}
SUBPACKAGES = ("physics", "planning", "control", "vision", "rig", "reporting", "plotting", "cli")


def test_top_level_gives_the_everyday_names():
    import magcarrier

    assert sorted(magcarrier.__all__) == sorted(["__version__", *EVERYDAY])
    for name, module in EVERYDAY.items():
        obj = getattr(magcarrier, name)
        assert obj.__module__ == module, (name, obj.__module__)
        assert obj is getattr(importlib.import_module(module), name)
    assert set(EVERYDAY) <= set(dir(magcarrier))
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        magcarrier.nonexistent  # noqa: B018


@pytest.mark.parametrize("sub", SUBPACKAGES)
def test_subpackage_all_resolves(sub):
    pkg = importlib.import_module(f"magcarrier.{sub}")
    assert pkg.__all__, f"magcarrier.{sub} exports nothing"
    assert len(set(pkg.__all__)) == len(pkg.__all__)
    for name in pkg.__all__:
        assert getattr(pkg, name) is not None, f"magcarrier.{sub}.{name}"


def test_detect_function_and_module_do_not_shadow_each_other():
    import magcarrier.vision
    from magcarrier.vision.detect import DetectorParams, Stages  # from the module

    detect_module = importlib.import_module("magcarrier.vision.detect")
    assert isinstance(detect_module, types.ModuleType)
    assert detect_module is sys.modules["magcarrier.vision.detect"]
    assert (DetectorParams, Stages) == (detect_module.DetectorParams, detect_module.Stages)
    assert isinstance(magcarrier.vision.detect, types.FunctionType)
    assert magcarrier.vision.detect is detect_module.detect
    simulator = importlib.import_module("magcarrier.control.simulator")
    assert importlib.import_module("magcarrier.control").simulate is simulator.simulate


def _imported_by(code: str, modules: list[str]) -> list[str]:
    """Which of ``modules`` a new interpreter has imported once it has run ``code``."""
    probe = (
        f"{code}\nimport json, sys\nprint(json.dumps([m for m in {modules!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def test_the_command_parser_builds_without_the_heavy_dependencies():
    """``magcarrier --help`` and every command's option parsing import none of OpenCV,
    pyserial, filterpy, scipy, numba, matplotlib, the vision package or the rig's control
    loop: each command imports what it runs only when it runs (a parser that named a study's
    constants through its module once made the command start 2.6 s instead of 0.4 s)."""
    heavy = ["cv2", "serial", "filterpy", "scipy", "numba", "matplotlib",
             "magcarrier.vision", "magcarrier.rig.run.loop"]  # fmt: skip
    assert _imported_by("from magcarrier.cli import build_parser\nbuild_parser()", heavy) == []


def test_rig_load_is_the_dataset_reader_and_rig_stays_light():
    import magcarrier.rig
    import magcarrier.rig.run.dataset as d

    assert magcarrier.rig.load is d.load
    heavy = ["cv2", "serial", "magcarrier.control", "magcarrier.vision"]
    assert _imported_by("import magcarrier.rig, magcarrier.rig.run.dataset", heavy) == []
