"""The lock files: they cover what the code imports, agree with pyproject.toml's ranges, and are what
the running environment holds (when it is the project's own .venv, made by `make setup`)."""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("twin", "recon", "export", "sim_tests")
LOCK_LINE = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def read_lock(path: Path) -> dict[str, str]:
    """Distribution name (canonical) -> pinned version, from a `uv pip compile` output file."""
    pins = {}
    for line in path.read_text().splitlines():
        m = LOCK_LINE.match(line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


LOCK = read_lock(ROOT / "requirements.lock")
BUILD_LOCK = read_lock(ROOT / "requirements-build.lock")


def third_party_imports() -> dict[str, list[str]]:
    """Top-level module name -> the files importing it, for every import in the project's packages that
    is neither the standard library nor the project itself (imports inside functions included)."""
    own = set(PACKAGES)
    found: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top in own or top in sys.stdlib_module_names or top == "__future__":
                        continue
                    found.setdefault(top, []).append(str(path.relative_to(ROOT)))
    return found


def owners_of(module: str) -> set[str]:
    """Distributions whose installed files include ``module``'s file (for a top-level compiled extension such as
    manifold3d's, which ``packages_distributions`` does not map)."""
    import importlib.util

    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        return set()
    origin = Path(spec.origin).resolve()
    return {canonicalize_name(d.metadata["Name"]) for d in md.distributions()
            if any(f.name == origin.name and Path(d.locate_file(f)).resolve() == origin for f in (d.files or []))}


def test_every_pin_is_exact_and_hashed():
    for path in (ROOT / "requirements.lock", ROOT / "requirements-build.lock"):
        text = path.read_text()
        blocks = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[-1])
        pinned = [b for b in blocks if LOCK_LINE.match(b)]
        assert pinned, path
        for b in pinned:
            assert "--hash=sha256:" in b, f"{path.name}: {b.splitlines()[0]} has no hash"
        unpinned = [ln for ln in text.splitlines() if re.match(r"^[A-Za-z0-9]", ln) and not LOCK_LINE.match(ln)]
        assert not unpinned, f"{path.name}: lines that are not exact pins: {unpinned}"


def test_the_lock_covers_every_third_party_import():
    """Every third-party top-level import of twin/, recon/, export/ and sim_tests/ is provided by a locked
    distribution (its name as the installed distributions map it, e.g. cv2 -> opencv-python-headless)."""
    provides = md.packages_distributions()
    imports = third_party_imports()
    assert {"numpy", "torch", "trimesh", "mujoco", "pxr"} <= set(imports)  # the scan sees the code
    locked = set(LOCK) | set(BUILD_LOCK)
    missing = {}
    for module, files in sorted(imports.items()):
        dists = {canonicalize_name(d) for d in provides.get(module, [])} or owners_of(module)
        if not dists & locked:
            missing[module] = (sorted(dists) or ["not installed"], files[:3])
    assert not missing, f"imported but not provided by a locked distribution: {missing}"


def test_pyproject_ranges_admit_the_locked_versions():
    """pyproject.toml keeps ranges (for library users) and the lock is one point inside them; the
    packages whose major versions have broken us carry upper bounds."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["dev"]]
    for req in reqs:
        name = canonicalize_name(req.name)
        assert name in LOCK, f"{req.name} is a dependency but not in requirements.lock"
        version = Version(LOCK[name])
        assert req.specifier.contains(version, prereleases=True), f"locked {name}=={version} is outside {req}"
    capped = {canonicalize_name(r.name) for r in reqs if any(s.operator in ("<", "<=", "~=", "==") for s in r.specifier)}
    for name in ("manifold3d", "trimesh", "numpy", "mujoco", "usd-core", "open3d", "warp-lang", "newton"):
        assert name in capped, f"{name} needs an upper bound in pyproject.toml"


def test_torch_is_the_cpu_build():
    assert LOCK["torch"].endswith("+cpu")


in_project_venv = Path(sys.prefix).resolve() == (ROOT / ".venv").resolve()


def installed_distributions() -> dict[str, str]:
    """Canonical name -> version of what is installed in this interpreter's site-packages, as `pip freeze`
    sees it. Only site-packages is read, not all of sys.path: importing ray puts its vendored copies
    (ray/thirdparty_files, colorama among them) on sys.path, and those are not installed distributions."""
    site = sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib")})
    return {canonicalize_name(d.metadata["Name"]): d.version for d in md.distributions(path=site)}


def test_a_vendored_copy_on_sys_path_is_not_an_installed_distribution(tmp_path, monkeypatch):
    """The CI failure of 2026-12-17: a worker that had imported ray saw ray's vendored colorama."""
    info = tmp_path / "vendored_only-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: vendored-only\nVersion: 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "vendored-only" in {canonicalize_name(d.metadata["Name"]) for d in md.distributions()}
    assert "vendored-only" not in installed_distributions()
    assert "numpy" in installed_distributions()


@pytest.mark.skipif(not in_project_venv, reason="not running in the project's .venv (made by `make setup`)")
def test_the_environment_is_exactly_the_lock():
    """`pip freeze` of .venv is requirements.lock: same distributions, same versions (the build tools pip,
    setuptools and wheel come from requirements-build.lock; the project itself is the editable install)."""
    installed = installed_distributions()
    installed.pop("twin", None)
    expected = {**LOCK, **BUILD_LOCK}
    assert installed == expected
