"""A cabinet whose door turns about an oblique hinge, written as a URDF, for tests and benchmarks.

The procedural categories hinge every door on a vertical or horizontal edge of an axis-aligned body.
Real objects (and real captures, whose world frame need not be upright) are not so kind. This writes
``oblique_door.urdf``: a hollow body open at the front (``-y``) and a door slab in front of it that
turns about a line in the front plane tilted ``tilt_deg`` from vertical, through the slab's front
lower-left corner. The slab is a plain box with no handle: half a turn about its own centre line maps
it onto itself, the symmetry that lets a registration take the mirror motion. Box primitives only,
so :func:`twin.urdf_import.load_urdf` reads it with no mesh files; ``twin synth --urdf`` renders it
(the joint's limits are 0 to ``upper`` rad; the synthesiser draws the two states within them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _box(name: str, centre, size, rpy=(0.0, 0.0, 0.0), rgba=None) -> str:
    xyz = " ".join(f"{c:.6f}" for c in centre)
    rot = " ".join(f"{c:.6f}" for c in rpy)
    dims = " ".join(f"{c:.6f}" for c in size)
    geom = f'<geometry><box size="{dims}"/></geometry>'
    mat = "" if rgba is None else f'<material name="{name}"><color rgba="{" ".join(f"{c:.4f}" for c in rgba)} 1"/></material>'
    return (f'<visual><origin xyz="{xyz}" rpy="{rot}"/>{geom}{mat}</visual>'
            f'<collision><origin xyz="{xyz}" rpy="{rot}"/>{geom}</collision>')


def write_oblique_door(folder: str | Path, tilt_deg: float = 9.0, size=(0.6, 0.4, 0.8), wall: float = 0.02,
                       upper: float = 2.0, one_colour: bool = False) -> Path:
    """Write ``folder/oblique_door.urdf`` and return its path.

    Args:
        tilt_deg: the hinge's lean from vertical (deg), within the front plane.
        size: the body's outer (width x, depth y, height z) in metres; the door slab is as wide and
            high as the body and ``wall`` thick, 2 mm in front of it.
        upper: the joint's upper limit (rad); 0 is closed.
        one_colour: body and door share one colour (no part-coded hue to separate them).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    W, D, H = (float(s) for s in size)
    t = float(wall)
    body_rgba = (0.62, 0.55, 0.45)
    door_rgba = body_rgba if one_colour else (0.35, 0.45, 0.6)
    boards = [("back", (0, D / 2 - t / 2, H / 2), (W, t, H)),
              ("left", (-W / 2 + t / 2, 0, H / 2), (t, D - 2 * t, H)),
              ("right", (W / 2 - t / 2, 0, H / 2), (t, D - 2 * t, H)),
              ("bottom", (0, -t / 2, t / 2), (W - 2 * t, D - t, t)),
              ("top", (0, -t / 2, H - t / 2), (W - 2 * t, D - t, t))]
    body = "".join(_box(f"body_{n}", c, s, rgba=body_rgba) for n, c, s in boards)
    a = np.radians(tilt_deg)
    up = np.array([np.sin(a), 0.0, np.cos(a)])  # along the hinge
    across = np.array([np.cos(a), 0.0, -np.sin(a)])  # from the hinge to the free edge
    back = np.array([0.0, 1.0, 0.0])
    hinge = np.array([-W / 2, -D / 2 - 0.002 - t, 0.01])  # the slab's front lower-left corner
    centre = up * H / 2 + across * W / 2 + back * t / 2  # the slab's centre in the joint frame
    axis = -up  # a positive angle swings the free edge to the front
    door = _box("door", centre, (W, t, H), rpy=(0.0, a, 0.0), rgba=door_rgba)
    urdf = f"""<?xml version="1.0"?>
<robot name="oblique_door">
  <link name="base">{body}</link>
  <link name="door">{door}</link>
  <joint name="door_hinge" type="revolute">
    <parent link="base"/><child link="door"/>
    <origin xyz="{hinge[0]:.6f} {hinge[1]:.6f} {hinge[2]:.6f}" rpy="0 0 0"/>
    <axis xyz="{axis[0]:.6f} {axis[1]:.6f} {axis[2]:.6f}"/>
    <limit lower="0" upper="{upper:.6f}" effort="10" velocity="1"/>
  </joint>
</robot>
"""
    path = folder / "oblique_door.urdf"
    path.write_text(urdf)
    return path
