"""The package's layers talk through public doors: no module imports a private
module or a ``_name`` of another module, nor reaches ``module._name`` of one it imported."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
SOURCES = sorted([*ROOT.glob("jaxbiman/**/*.py"), *ROOT.glob("sweeps/*.py")])


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def violations(path: Path) -> list[str]:
    """Private imports and private attribute reads of imported modules in one file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found, modules = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            parts = (node.module or "").split(".")
            if any(_private(p) for p in parts if p):
                found.append(f"line {node.lineno}: from {node.module} import ...")
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"line {node.lineno}: imports {alias.name} from {node.module}")
                modules.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if any(_private(p) for p in alias.name.split(".")):
                    found.append(f"line {node.lineno}: import {alias.name}")
                modules.add((alias.asname or alias.name).split(".")[0])
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and _private(node.attr)
                and isinstance(node.value, ast.Name) and node.value.id in modules):
            found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_reaches_a_private_name_of_another(path):
    assert violations(path) == []


def test_the_checker_catches_private_reaches(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from ._algebra import mv\nfrom . import simulate\n"
                   "from .robot import _chain\nx = simulate._evaluate_jit\n")
    assert len(violations(bad)) == 3


#: the package's folders from the bottom up: a module imports only from its own layer or the
#: ones below it (docs/ARCHITECTURE.md); the package's face (``cli``, ``bench``, ``__init__``)
#: sits on top of them all
LAYERS = ("core", "arms", "models", "engine", "views", "studies")


def _layer(module: str) -> int:
    """The rank of a dotted ``jaxbiman...`` module's layer (len(LAYERS) for the face)."""
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else len(LAYERS)


def upward_imports(path: Path, root: Path = ROOT) -> list[str]:
    """The imports of one package file that reach a layer above its own."""
    rel = path.relative_to(root).with_suffix("")
    here = list(rel.parts[:-1]) if rel.name == "__init__" else list(rel.parts)
    own, found = _layer(".".join(here)), []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        targets = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level] if rel.name != "__init__" else \
                    here[: len(here) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [module] if node.module else [f"{module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        for target in targets:
            if target.startswith("jaxbiman") and _layer(target) > own:
                found.append(f"line {node.lineno}: {target}")
    return found


PACKAGE = sorted(ROOT.glob("jaxbiman/**/*.py"))


@pytest.mark.parametrize("path", PACKAGE, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_from_a_layer_above_its_own(path):
    assert upward_imports(path) == []


def test_every_module_sits_in_a_layer_folder():
    face = {"jaxbiman/__init__.py", "jaxbiman/cli.py"}
    loose = [str(p.relative_to(ROOT)) for p in PACKAGE if str(p.relative_to(ROOT)) not in face
             and p.relative_to(ROOT).parts[1] not in (*LAYERS, "bench")]
    assert loose == []


def test_the_layer_checker_catches_an_upward_import(tmp_path):
    models = tmp_path / "jaxbiman" / "models"
    models.mkdir(parents=True)
    (models / "bad.py").write_text("from ..engine.simulate import evaluate\n"
                                   "from ..core import algebra\nfrom . import control\n"
                                   "from ..studies import sweep\nimport jaxbiman.views.plots\n")
    assert upward_imports(models / "bad.py", tmp_path) == [
        "line 1: jaxbiman.engine.simulate", "line 4: jaxbiman.studies",
        "line 5: jaxbiman.views.plots"]


DOCUMENTED = sorted({*ROOT.glob("*.md"), *ROOT.glob("docs/**/*.md"),
                     *ROOT.glob("notebooks/*.ipynb"), *ROOT.glob("sweeps/*.py"),
                     *ROOT.glob("benchmarks/*.py"), *ROOT.glob("tests/*.py")} - {Path(__file__)})


def test_every_documented_short_name_resolves():
    """``jb.NAME`` and ``jb.MODULE.NAME`` in the README, docs, notebooks, sweeps, benchmarks and
    tests exist: the public surface outlives where the folders keep the modules."""
    import re

    import jaxbiman as jb

    names = {m for path in DOCUMENTED
             for m in re.findall(r"\bjb\.([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)?)", path.read_text())}
    assert len(names) > 20
    missing = []
    for dotted in sorted(names):
        obj = jb
        for part in dotted.split("."):
            if not hasattr(obj, part):
                missing.append(dotted)
                break
            obj = getattr(obj, part)
    assert missing == []


def test_short_module_names_are_the_layered_modules():
    import importlib

    import jaxbiman as jb

    for name, path in jb.MODULES.items():
        assert getattr(jb, name) is importlib.import_module(f"jaxbiman.{path}")
    with pytest.raises(AttributeError, match="no attribute 'simulation'"):
        _ = jb.simulation
