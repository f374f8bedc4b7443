"""docs/ARCHITECTURE.md and docs/REFERENCES.md stay true to the code.

The architecture page is the contract between modules: every library module must have a
row, every row must name a module that exists, and every public name a row lists must be
importable from that module (or be a method, field or parameter of something it defines).
Every short citation ("Author et al. (YEAR)", "Author and Author (YEAR)") in a docstring must
have its full entry in the bibliography.
"""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
import keyword
import pkgutil
import re
from pathlib import Path

import pytest

import struct2hair

ROOT = Path(__file__).resolve().parents[1]
ARCHITECTURE = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
REFERENCES = (ROOT / "docs" / "REFERENCES.md").read_text(encoding="utf-8")


# ``.npz``, ``.glb``: rows quote file extensions, which look like attributes.
_FILE_EXTENSIONS = {"npz", "npy", "json", "glb", "gltf", "usd", "usda", "usdc", "data", "hair",
                    "obj", "png", "stl", "ply"}


def _library_rows() -> dict[str, str]:
    """``{module name: row text}`` of the library table (rows starting with ``| `x.py` ``)."""
    rows: dict[str, str] = {}
    for line in ARCHITECTURE.splitlines():
        m = re.match(r"^\| `([a-z_][a-z0-9_]*)(?:\.py|/)` \|(.*)$", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def _library_modules() -> list[str]:
    """Top-level modules and packages of ``struct2hair`` (the CLI package is documented apart)."""
    names = []
    for info in pkgutil.iter_modules(struct2hair.__path__):
        if info.name.startswith("_") or info.name == "cli":
            continue
        names.append(info.name)
    return sorted(names)


def _known_names(module) -> set[str]:
    """Everything a row may legitimately name for ``module``: its attributes, the methods,
    fields and properties of its classes, the parameters of its functions, builtins, and
    the classes of other library modules (rows name the types they take)."""
    names = set(dir(module)) | set(dir(builtins)) | _FILE_EXTENSIONS
    for other in _library_modules():
        mod = importlib.import_module(f"struct2hair.{other}")
        names |= {k for k, v in vars(mod).items() if inspect.isclass(v)}
    members = list(vars(module).values())
    if hasattr(module, "__path__"):  # a package: its submodules' names count too
        for info in pkgutil.iter_modules(module.__path__):
            sub = importlib.import_module(f"{module.__name__}.{info.name}")
            names |= set(dir(sub))
            members += list(vars(sub).values())
    for obj in members:
        if inspect.isclass(obj):
            names |= set(dir(obj))
            names |= set(getattr(obj, "__annotations__", {}))
            names |= set(getattr(obj, "model_fields", {}) or {})
            candidates = [getattr(obj, "__init__", None)] + [
                v for v in vars(obj).values() if callable(v)
            ]
        elif callable(obj):
            candidates = [obj]
        else:
            continue
        for fn in candidates:
            try:
                names |= set(inspect.signature(fn).parameters)
            except (TypeError, ValueError):
                pass
    return names


def _row_names(row: str) -> set[str]:
    """Identifiers a row presents as API: backticked calls ``name(...)``, attributes
    ``.name`` and bare class or constant names (``Strands``, ``FAMILIES``).  Bare lowercase
    words are left out: rows also quote values (stage names, error codes, dict keys)."""
    found = set()
    for token in re.findall(r"`([^`]+)`", row):
        token = token.strip()
        call = re.match(r"^\.?([A-Za-z_]\w*)\(", token) or re.match(r"^\.([A-Za-z_]\w*)$", token)
        bare = re.match(r"^([A-Z]\w+)$", token)
        m = call or bare
        if m and not keyword.iskeyword(m.group(1)):
            found.add(m.group(1))
    return found


def test_every_library_module_has_a_row_and_every_row_a_module():
    rows = _library_rows()
    modules = _library_modules()
    assert sorted(set(modules) - set(rows)) == [], "modules missing from docs/ARCHITECTURE.md"
    assert sorted(set(rows) - set(modules)) == [], "rows naming no module of struct2hair/"


@pytest.mark.parametrize("name", sorted(_library_rows()))
def test_every_name_a_row_lists_exists(name):
    module = importlib.import_module(f"struct2hair.{name}")
    known = _known_names(module)
    # Literal values quoted in rows ("gabor", "auto") and type names are not API names.
    ignore = {"None", "True", "False", "int", "float", "str", "bool", "dict", "list", "tuple"}
    missing = sorted(n for n in _row_names(_library_rows()[name]) - ignore if n not in known)
    assert missing == [], f"docs/ARCHITECTURE.md row {name}.py lists names {name} lacks"


_CITATION = re.compile(
    r"\b([A-Z][a-zà-ÿ]+(?:, [A-Z][a-zà-ÿ]+)*(?:,? (?:and|&) [A-Z][a-zà-ÿ]+| et al\.)),? "
    r"\(?((?:19|20)\d\d)\)?"
)


def _docstring_citations() -> set[tuple[str, str]]:
    cited = set()
    for path in sorted((ROOT / "struct2hair").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef,
                                     ast.AsyncFunctionDef)):
                continue
            doc = ast.get_docstring(node) or ""
            for author, year in _CITATION.findall(doc.replace("\n", " ")):
                if "et al" in author or " and " in author or "&" in author:
                    cited.add((author.split()[0].rstrip(","), year))
    return cited


def test_every_cited_work_is_in_the_bibliography():
    cited = _docstring_citations()
    assert cited, "the citation pattern found nothing: the test would be vacuous"
    entries = re.findall(r"^- \*\*(.+?)\*\*", REFERENCES, flags=re.M)
    listed = {(e.split()[0], y) for e in entries for y in re.findall(r"\((\d{4})\)", e)}
    missing = sorted(f"{a} ({y})" for a, y in cited if (a, y) not in listed)
    assert missing == [], "cited in docstrings but missing from docs/REFERENCES.md"
