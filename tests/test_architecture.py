"""Layering of core/, read from the imports of every module: the stages come in the paper's order
and a stage never imports a later one; core never imports qgis (it runs from plain Python too)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "core"
STAGES = ("preparation", "roof_shape", "primitives", "models", "evaluation")
DRIVERS = ("pipeline.py", "tiles.py")   # above the stages: they chain them


def _imported_modules(path: Path, source: str = None):
    """Dotted names (relative ones resolved inside the package 'core') of every import in a module,
    at any depth (imports inside functions count too)."""
    package = ["core", *path.relative_to(CORE).parent.parts]
    for node in ast.walk(ast.parse(path.read_text() if source is None else source, str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            yield module
            if not node.module:  # "from . import x": x may be a module
                yield from (f"{module}.{alias.name}" for alias in node.names)


def _stage_of(module: str):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "core" and parts[1] in STAGES else None


MODULES = sorted(CORE.rglob("*.py"))


def test_the_import_reader_sees_relative_and_function_level_imports():
    source = "import numpy\nfrom ..errors import E\ndef f():\n    from ..models.roof_boundary import g\n"
    names = set(_imported_modules(CORE / "preparation" / "x.py", source))
    assert names == {"numpy", "core.errors", "core.models.roof_boundary"}


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(CORE)))
def test_no_stage_imports_a_later_stage(path):
    own = _stage_of(".".join(["core", *path.relative_to(CORE).with_suffix("").parts]))
    if own is None:
        # shared modules at the top of core (and io, synthetic) are not stages; the top ones import no stage
        if path.parent == CORE and path.name not in DRIVERS:
            assert not [m for m in _imported_modules(path) if _stage_of(m)], f"{path.name} imports a stage"
        return
    later = {s for s in STAGES[STAGES.index(own) + 1:]}
    bad = sorted(m for m in _imported_modules(path) if _stage_of(m) in later)
    assert not bad, f"core/{path.relative_to(CORE)} (stage {own}) imports a later stage: {bad}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(CORE)))
def test_core_never_imports_qgis(path):
    bad = sorted(m for m in _imported_modules(path) if m.split(".")[0] in ("qgis", "processing", "PyQt5"))
    assert not bad, f"core/{path.relative_to(CORE)} imports {bad}"
