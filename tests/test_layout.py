"""The package layout and its dependency walls, checked on the AST import graph.

Every ``magcarrier/**/*.py`` is parsed with :mod:`ast`; every import is collected —
module top, lazy imports inside functions and ``if TYPE_CHECKING:`` blocks alike —
and ``magcarrier.*`` targets are resolved to their layer (the first folder under
``magcarrier/``). The walls are those of the project brief:

* the shared base modules (``validation``, ``paper``, ``artifacts``, ``resources``) import
  no layer;
* ``physics`` imports nothing of planning, control, vision or rig;
* ``planning`` imports physics at most;
* ``control`` never imports vision or rig;
* ``vision`` never imports control or rig;
* nothing outside ``rig/`` and ``cli/`` imports ``rig/``, except ``experiments/``;
* ``plotting`` imports no experiment and no rig module.

A violation fails naming ``file:line``, the import as written and the wall it breaks.
"""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "magcarrier"

#: Top-level modules shared by every layer; they import no layer themselves.
BASE = frozenset({"validation", "paper", "artifacts", "resources"})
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
    "reporting": (frozenset({"rig"}), "nothing outside rig/, cli/, experiments/ imports rig/"),
    "sweep": (
        frozenset({"vision", "rig", "experiments", "plotting"}),
        "sweep runs simulations (physics, planning, control) and imports no experiment",
    ),
}
#: Layers that may import ``rig``.
RIG_USERS = frozenset({"rig", "cli", "experiments"})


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


def imports_of(path: Path) -> list[Import]:
    """Every ``magcarrier.*`` import in ``path``, anywhere in the file."""
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found: list[Import] = []
    for node in ast.walk(tree):  # walks function bodies and TYPE_CHECKING blocks too
        if not isinstance(node, ast.Import | ast.ImportFrom):
            continue
        text = " ".join((ast.get_source_segment(source, node) or "").split())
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
    return found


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
    return "base"  # validation, paper, artifacts, resources, __version__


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
        "    import magcarrier.rig.link\n"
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


# --- the walls -------------------------------------------------------------------------


def test_dependency_walls():
    n_imports = sum(len(imports_of(p)) for p in source_files())
    assert n_imports > 200, f"only {n_imports} magcarrier imports found: is the scan broken?"
    found = violations()
    assert not found, "dependency walls broken:\n  " + "\n  ".join(found)


def test_importing_magcarrier_loads_no_layer():
    """``import magcarrier`` stays cheap and never loads ``rig`` (the everyday names are lazy)."""
    code = (
        "import json, sys, magcarrier\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('magcarrier'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == ["magcarrier"]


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


def test_rig_load_is_the_dataset_reader_and_rig_stays_light():
    code = (
        "import json, sys, magcarrier.rig, magcarrier.rig.dataset as d\n"
        "heavy = ['cv2', 'serial', 'magcarrier.control', 'magcarrier.vision']\n"
        "print(json.dumps([magcarrier.rig.load is d.load, [m for m in heavy if m in sys.modules]]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == [True, []]
