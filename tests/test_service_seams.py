"""Dependencies point one way: ``service`` and ``worker`` never import each other; both
stand on ``db`` (settings, logging, data access) and ``struct2hair``."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import tomllib
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
import typer
from typer.core import TyperCommand, TyperGroup

ROOT = Path(__file__).resolve().parents[1]
#: The options each plugin command must keep (the e2e and shutdown tests launch them).
_PLUGIN_OPTIONS = {"serve": {"--host", "--port", "--workers"},
                   "worker": {"--max-jobs", "--exit-when-idle"}}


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
    # Every shipped package but the service itself (tests and benchmarks are its clients).
    shipped = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"]["find"]["include"]
    packages = sorted({name.rstrip("*") for name in shipped} - {"service"})
    assert {"struct2hair", "worker", "db"} <= set(packages)
    offenders = [str(p.relative_to(ROOT)) for package in packages
                 for p in (ROOT / package).rglob("*.py") if "service" in _imported_roots(p)]
    assert not offenders, offenders
    # ... and the service imports nothing of the worker either.
    assert not [p for p in (ROOT / "service").rglob("*.py") if "worker" in _imported_roots(p)]


def test_the_library_imports_no_service_worker_or_db():
    offenders = {str(p.relative_to(ROOT)): sorted(_imported_roots(p) & {"service", "worker", "db"})
                 for p in (ROOT / "struct2hair").rglob("*.py")}
    assert not {k: v for k, v in offenders.items() if v}


def test_importing_the_cli_loads_neither_service_nor_worker():
    code = ("import sys, struct2hair.cli\n"
            "print(sorted(m for m in sys.modules\n"
            "             if m.split('.')[0] in {'service', 'worker', 'db'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def _declared_plugins() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return project["entry-points"]["struct2hair.cli"]


def test_each_declared_cli_plugin_is_a_command_with_its_options():
    from struct2hair.cli import PLUGIN_GROUP

    declared = _declared_plugins()
    assert set(declared) == set(_PLUGIN_OPTIONS)
    for name, value in declared.items():
        command = typer.main.get_command(EntryPoint(name, value, PLUGIN_GROUP).load())
        assert isinstance(command, TyperCommand) and not isinstance(command, TyperGroup)
        options = {o for p in command.params for o in p.opts}
        assert _PLUGIN_OPTIONS[name] <= options, (name, options)


def test_the_cli_finds_the_declared_commands_through_entry_points(tmp_path):
    # A distribution on the path that declares pyproject's group, as `pip install -e .` does
    # (the shared install's metadata may predate the group).
    dist = tmp_path / "struct2hair_plugins_probe-0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: struct2hair-plugins-probe\n"
                                   "Version: 0\n")
    (dist / "entry_points.txt").write_text(
        "[struct2hair.cli]\n" + "".join(f"{k} = {v}\n" for k, v in _declared_plugins().items()))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    for name, options in _PLUGIN_OPTIONS.items():
        out = subprocess.run([sys.executable, "-m", "struct2hair", name, "--help"], cwd=ROOT,
                             capture_output=True, text=True, timeout=120, env=env)
        assert out.returncode == 0, out.stderr
        assert all(o in out.stdout for o in options), out.stdout
    out = subprocess.run([sys.executable, "-m", "struct2hair", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0 and "serve" in out.stdout and "worker" in out.stdout
    assert "head" in out.stdout  # the built-in commands are still there
