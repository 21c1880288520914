"""Names of twins, parts and joints: one rule, checked where a twin enters, and the identifier each becomes.

A name is letters, digits, ``_`` and ``-`` (it becomes a file stem, a URDF/MJCF name and a USD prim
path). The exporters write :func:`safe_name` of it (``-`` is not an identifier character in USD), so
two names that differ only there (``door-1``, ``door_1``) would become one: such pairs are refused
by :func:`colliding`, not silently merged.
"""

from __future__ import annotations

import re

NAME_RULE = re.compile(r"[A-Za-z0-9_-]+")
NAME_RULE_TEXT = "letters, digits, '_' or '-'"


def is_valid_name(name: object) -> bool:
    return isinstance(name, str) and NAME_RULE.fullmatch(name) is not None


def safe_name(name: str) -> str:
    """The identifier a name becomes in every export: a valid file stem, XML name and USD prim name."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return s if s and not s[0].isdigit() else f"_{s}"


def colliding(names: list[str]) -> list[tuple[str, str]]:
    """Pairs of distinct names that become the same identifier under :func:`safe_name`."""
    seen: dict[str, str] = {}
    out = []
    for n in names:
        s = safe_name(n)
        if s in seen and seen[s] != n:
            out.append((seen[s], n))
        seen.setdefault(s, n)
    return out


def name_from(text: str, fallback: str) -> str:
    """A valid name made from free text (a folder name, a URDF's robot name): other characters become ``_``."""
    s = re.sub(r"[^A-Za-z0-9_-]", "_", text or "")
    return s if s.strip("_") else fallback
