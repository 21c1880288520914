"""The one report type every simulator check writes into: a measured figure against a threshold."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Literal

Status = Literal["pass", "fail", "skip"]


@dataclass
class Check:
    """One check on one simulator.

    Attributes:
        check: ``load``, ``structure``, ``joint_ranges``, ``replay``, ``geometry``, ``depth``,
            ``stability``, ``contacts``, ``mass``, ``usd_validation``, ``fk_vs_authored``.
        simulator: e.g. ``mujoco/mjcf``, ``pybullet/urdf``, ``newton/usd``.
        status: ``pass``, ``fail``, or ``skip`` (with the reason in ``detail``: never silent).
        value: the measured figure (the worst case), in ``unit``.
        threshold: the limit it is held to (``value <= threshold`` passes unless ``detail`` says otherwise).
    """

    check: str
    simulator: str
    status: Status
    value: float | None = None
    threshold: float | None = None
    unit: str = ""
    detail: str = ""

    @property
    def passed(self) -> bool:
        return self.status != "fail"


def measured(check: str, simulator: str, value: float, threshold: float, unit: str, detail: str = "") -> Check:
    """A check that passes when ``value <= threshold`` (NaN fails)."""
    ok = value is not None and math.isfinite(value) and value <= threshold
    return Check(check, simulator, "pass" if ok else "fail", float(value), float(threshold), unit, detail)


def at_least(check: str, simulator: str, value: float, threshold: float, unit: str, detail: str = "") -> Check:
    """A check that passes when ``value >= threshold`` (NaN fails); its detail says so."""
    ok = value is not None and math.isfinite(value) and value >= threshold
    return Check(check, simulator, "pass" if ok else "fail", float(value), float(threshold), unit,
                 f"at least the threshold; {detail}" if detail else "at least the threshold")


@dataclass
class Report:
    target: str
    checks: list[Check] = field(default_factory=list)
    assets: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return all(c.passed for c in self.checks) and bool(self.checks)

    @property
    def failures(self) -> list[Check]:
        return [c for c in self.checks if c.status == "fail"]

    def add(self, c: Check) -> None:
        self.checks.append(c)

    def to_json(self) -> dict:
        return {"target": self.target, "ok": self.ok, "assets": self.assets, "seconds": round(self.seconds, 3),
                "failed": [f"{c.check} ({c.simulator})" for c in self.failures],
                "checks": [{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                            for k, v in asdict(c).items()} for c in self.checks]}

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=2)

    def table(self) -> str:
        """A plain-text table (one row per check), the same content as the JSON."""
        rows = [("check", "simulator", "status", "value", "threshold", "detail")]
        for c in self.checks:
            val = "" if c.value is None else f"{c.value:.3g} {c.unit}".strip()
            thr = "" if c.threshold is None else f"{c.threshold:.3g} {c.unit}".strip()
            rows.append((c.check, c.simulator, c.status.upper(), val, thr, c.detail))
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        lines = []
        for k, r in enumerate(rows):
            lines.append("  ".join(r[i].ljust(widths[i]) for i in range(5)) + "  " + r[5])
            if k == 0:
                lines.append("  ".join("-" * w for w in widths) + "  ------")
        verdict = "PASS" if self.ok else f"FAIL ({len(self.failures)} failed)"
        lines.append(f"\n{self.target}: {verdict} in {self.seconds:.1f} s")
        return "\n".join(lines)
