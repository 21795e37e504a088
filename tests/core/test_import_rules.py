"""dava_core's subpackages import only what their docstrings allow (dava_core/__init__.py).

Every import statement counts, the lazy ones inside functions too: a model module that imported
the tracking code inside a method would still tie the model to MLflow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import dava_core
import pytest

ROOT = Path(dava_core.__file__).parent
SUBPACKAGES = ("data", "models", "training", "evaluation", "analysis", "experiments")
# subpackage -> the dava_core subpackages (or single modules) it may import
ALLOWED: dict[str, set[str]] = {
    "data": {"data"},
    "models": {"models", "data"},
    "evaluation": {"evaluation", "models", "data"},
    "training": {"training", "models", "data", "evaluation"},
    "analysis": {"analysis", "models", "data", "evaluation", "training"},
    "experiments": set(SUBPACKAGES) | {"conf"},
}


def dava_imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, 'sub.module') for every dava_core import in ``path`` (a file under ``root``, the
    dava_core folder), relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = path.relative_to(root).with_suffix("").parts  # ('models', 'family')
    out = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = list(here[:-1])[: len(here) - node.level]
                mod = ".".join(["dava_core", *base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" for a in node.names]  # a name may be a submodule
        for name in names:
            parts = name.split(".")
            if parts[0] == "dava_core" and len(parts) > 1:
                out.append((node.lineno, ".".join(parts[1:3])))
    return out


def allowed(sub: str, target: str) -> bool:
    rules = ALLOWED[sub]
    return target.split(".")[0] in rules or target in rules


@pytest.mark.parametrize("sub", SUBPACKAGES)
def test_subpackage_imports_follow_the_rules(sub: str) -> None:
    bad = []
    for path in sorted((ROOT / sub).rglob("*.py")):
        for line, target in dava_imports(path):
            if not allowed(sub, target):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports dava_core.{target}")
    assert not bad, f"{sub} may import only {sorted(ALLOWED[sub])}:\n" + "\n".join(bad)


def test_no_module_is_left_at_the_top_level() -> None:
    """Every module lives in a subpackage (the top level is the package docstring)."""
    assert sorted(p.name for p in ROOT.glob("*.py")) == ["__init__.py"]


def test_the_checker_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    fake = tmp_path / "dava_core"
    (fake / "models").mkdir(parents=True)
    mod = fake / "models" / "bad.py"
    mod.write_text("from .part import x\n\ndef f():\n    from dava_core.experiments import "
                   "tracking\n    import dava_core.evaluation.rollout\n")
    found = [t for _, t in dava_imports(mod, root=fake)]
    assert found == ["models.part", "experiments.tracking", "evaluation.rollout"]
    assert not allowed("models", "experiments.tracking")
    assert not allowed("models", "evaluation.rollout") and allowed("models", "models.part")
