"""Simulator validation of exported assets: ``validate`` (used by ``twin validate``) and ``assert_valid``.

Use from a pytest suite::

    from sim_tests import assert_valid

    def test_my_asset():
        assert_valid("exports/", twin="twin_out")   # raises AssertionError naming every failed check
"""

import os

# Offscreen OpenGL without a display for MuJoCo's renderer (the render_* checks); read when mujoco
# is first imported, so before any simulator module is.
os.environ.setdefault("MUJOCO_GL", "egl")

from sim_tests.report import Check, Report  # noqa: E402
from sim_tests.validate import assert_valid, validate  # noqa: E402

__all__ = ["validate", "assert_valid", "Report", "Check"]
