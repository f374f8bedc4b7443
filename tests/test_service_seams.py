"""Dependencies point one way: ``service`` and ``worker`` never import each other; both
stand on ``db`` (settings, logging, data access) and ``struct2hair``."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The composition root: ``struct2hair serve`` starts the service (a lazy import).
_LAUNCHER = ROOT / "struct2hair" / "cli" / "serve.py"


@pytest.mark.parametrize(("package", "forbidden"), [("service", "worker"), ("worker", "service"),
                                                    ("db", "service"), ("db", "worker")])
def test_importing_one_side_does_not_load_the_other(package, forbidden):
    # Every module of the package, in a fresh interpreter (sys.modules starts empty).
    modules = sorted({".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(
        ".__init__") for p in (ROOT / package).rglob("*.py")
        if "migrations" not in p.parts and p.name != "__main__.py"})
    code = ("import importlib, sys\n"
            f"for name in {modules!r}: importlib.import_module(name)\n"
            f"print(sorted(m for m in sys.modules if m == {forbidden!r} "
            f"or m.startswith({forbidden + '.'!r})))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"importing {package} loaded {out.stdout.strip()}"


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_no_module_outside_service_imports_service():
    offenders = []
    for package in ("db", "worker", "struct2hair"):
        for path in (ROOT / package).rglob("*.py"):
            if path != _LAUNCHER and "service" in _imported_roots(path):
                offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, offenders
    # ... and the worker side imports nothing of the service either (the CLI aside).
    assert not [p for p in (ROOT / "service").rglob("*.py") if "worker" in _imported_roots(p)]
