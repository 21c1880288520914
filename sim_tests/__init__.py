"""Simulator validation of exported assets: ``validate`` (used by ``twin validate``) and ``assert_valid``.

Use from a pytest suite::

    from sim_tests import assert_valid

    def test_my_asset():
        assert_valid("exports/", twin="twin_out")   # raises AssertionError naming every failed check
"""

import twin  # noqa: F401 - sets MuJoCo's offscreen backend before any simulator module imports mujoco
from sim_tests.report import Check, Report
from sim_tests.validate import assert_valid, validate

__all__ = ["validate", "assert_valid", "Report", "Check"]
