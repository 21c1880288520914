"""Imports that can fail for reasons outside Python, turned into messages that name the fix."""

from __future__ import annotations

import importlib
from types import ModuleType

from twin.errors import MissingDependencyError

# Shared library -> Debian package that provides it.
SYSTEM_PACKAGES = {
    "libusb-1.0": "libusb-1.0-0",
    "libGL": "libgl1",
    "libEGL": "libegl1",
    "libgomp": "libgomp1",
    "libX11": "libx11-6",
}


def require(module: str) -> ModuleType:
    """Import ``module``; a missing shared library raises an error naming the Debian package."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        msg = str(exc)
        for lib, pkg in SYSTEM_PACKAGES.items():
            if lib in msg:
                raise MissingDependencyError(
                    f"{module} cannot load the system library {lib} ({msg}); install the Debian package "
                    f"'{pkg}' (as root: apt-get install -y {pkg}, or run `make setup`)") from None
        raise MissingDependencyError(f"Python package {module!r} is missing or broken ({msg}); run `make setup`") from None


def open3d() -> ModuleType:
    """open3d, its own log (RANSAC's fallback notices and the like) limited to errors: our messages say what happened."""
    o3d = require("open3d")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


def ray() -> ModuleType:
    """Ray, for ``twin bench --ray`` (multi-machine benchmark runs)."""
    return require("ray")
