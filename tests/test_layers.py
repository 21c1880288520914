"""The house: which layer may import which, and how big a module or a function may grow.

Floors (docs/architecture.md):
  ground -- ``twin/`` (data model, capture, camera, geometry, errors, atomic files, mesh utilities)
  middle -- ``recon/``, ``export/``, ``sim_tests/`` and the capture generator ``twin/synth/``; each
            imports the ground floor and itself; the generator also writes its ground-truth URDF
            with ``export``'s writer
  top    -- ``twin/app/`` (CLI, pipeline, bench, report, demo) and ``python -m twin``: anything
An arrow against the floors, or a private name (``_x``) imported from another module, fails here.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "recon", "export", "sim_tests")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80

ALLOWED = {
    "ground": {"ground"},
    "recon": {"ground", "recon"},
    "export": {"ground", "export"},
    "sim_tests": {"ground", "sim_tests"},
    "synth": {"ground", "synth", "export"},
    "app": {"ground", "recon", "export", "sim_tests", "synth", "app"},
}


def layer(module: str) -> str | None:
    top = module.split(".")[0]
    if top not in PACKAGES:
        return None
    if module.startswith(("twin.app", "twin.__main__")) or module == "twin.__main__":
        return "app"
    if module.startswith("twin.synth"):
        return "synth"
    return "ground" if top == "twin" else top


def modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT)
            name = ".".join(rel.with_suffix("").parts)
            yield rel.as_posix(), name.removesuffix(".__init__"), ast.parse(path.read_text(), str(path))


def imports(tree):
    """(imported module, names, line) for every import statement, at any depth (deferred imports count)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, [a.name for a in node.names], node.lineno


def test_no_import_goes_against_the_floors():
    bad = []
    for rel, name, tree in modules():
        here = layer(name)
        for target, _, line in imports(tree):
            there = layer(target)
            if there is not None and there not in ALLOWED[here]:
                bad.append(f"{rel}:{line}: {here} imports {target} ({there})")
    assert not bad, "\n".join(bad)


def test_no_private_name_is_imported_from_another_module():
    bad = [f"{rel}:{line}: from {target} import {n}"
           for rel, name, tree in modules() for target, names, line in imports(tree)
           for n in names if n.startswith("_") and not n.startswith("__") and target != name and layer(target)]
    assert not bad, "\n".join(bad)


def test_modules_and_functions_stay_small():
    bad = []
    for rel, _, tree in modules():
        n = len((ROOT / rel).read_text().splitlines())
        if n > MAX_MODULE_LINES:
            bad.append(f"{rel}: {n} lines (at most {MAX_MODULE_LINES})")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    bad.append(f"{rel}:{node.lineno}: {node.name} is {length} lines (at most {MAX_FUNCTION_LINES})")
    assert not bad, "\n".join(bad)


def test_the_rules_catch_what_they_forbid():
    """The checks themselves: an upward import and a private import are seen."""
    tree = ast.parse("def f():\n    from twin.app.cli import main\nfrom recon.motion_init import _icp\n")
    found = list(imports(tree))
    assert ("twin.app.cli", ["main"], 2) in found and ("recon.motion_init", ["_icp"], 3) in found
    assert layer("twin.app.cli") not in ALLOWED[layer("twin.model")]
    assert layer("export.urdf") not in ALLOWED[layer("recon.pipeline")]
    assert layer("sim_tests.validate") in ALLOWED[layer("twin.app.pipeline")]
