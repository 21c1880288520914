"""twin: simulation-ready digital twins of articulated objects from two-state RGB-D captures.

The Python API mirrors the CLI (same defaults, same errors)::

    import twin

    capture = twin.load_capture("my_capture")          # default: the bundled demo capture
    tw = twin.reconstruct(capture, out="twin_out")     # labels="auto", profile="cpu", as `twin reconstruct`
    result = twin.export(tw, "twin_out/export")        # URDF, MJCF, USD, as `twin export`
    report = twin.validate("twin_out/export", twin=tw) # as `twin validate`; report.ok, report.table()

    scene = twin.Scene("kitchen")                      # as `twin scene`
    scene.add("twin_out/export", "cabinet", pos=(1.0, 0.0, 0.0), yaw=1.57)
    scene.write("kitchen")

The names resolve on first use, so ``import twin.model`` stays light (no torch, no simulators).
"""

from __future__ import annotations

import importlib
import os

# MuJoCo's offscreen renderer (twin validate --capture, twin report) without a display: MuJoCo reads
# this when it is first imported, and every part of twin imports this package before it does.
os.environ.setdefault("MUJOCO_GL", "egl")

_API = {
    "load_capture": "twin.app.pipeline", "reconstruct": "twin.app.pipeline", "load": "twin.app.pipeline",
    "export": "twin.app.pipeline", "validate": "twin.app.pipeline", "Scene": "twin.app.pipeline",
    "Twin": "twin.model", "Capture": "twin.capture", "TwinError": "twin.errors",
    "ReconConfig": "recon.config", "ExportOptions": "export.options", "CollisionOptions": "export.options",
    "JointDynamics": "export.options", "Thresholds": "sim_tests.checks",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'twin' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
