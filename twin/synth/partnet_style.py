"""PartNet-Mobility-style model folders, with the defects real dataset meshes have, for tests.

PartNet-Mobility's terms forbid redistributing its models, so tests cannot ship them. This writes
a storage cabinet the way that dataset does: ``mobility.urdf`` with an empty ``base`` link fixed
to the body, one OBJ per board under ``textured_objs/`` with every vertex repeated per face,
visual origins that undo the link frames, a size-normalised model (``scale`` gives metres), and:

* open surfaces: the body's side panels are two separate sheets (inside and outside), no edges;
* a board duplicated as an overlapping shard, 0.1 mm off;
* flipped faces, zero-area faces, unreferenced vertices and a T-junction;
* a door with a UV-textured OBJ + MTL + PNG, hinged inside its edge (the edge sweeps through the
  side panel), and a knob on the door (a ``continuous`` joint
  whose parent is not the base: a chain two deep);
* a drawer that is an open box of five boards.

The physical truth is returned with it: every board's true solid volume, so tests can check the
mass an export derives against the closed form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.imageio import write_png

BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])  # outward for _box_corners


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    return np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                     [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)


@dataclass
class PartnetStyleModel:
    """What :func:`write_cabinet` wrote.

    Attributes:
        urdf: the ``mobility.urdf``.
        scale: multiply the model's lengths by this for metres.
        solid_volume: true material volume per link (m^3, in metres), the boards counted once.
        size: (3,) outer size of the body in metres.
        wall: board thickness (m).
    """

    urdf: Path
    scale: float
    solid_volume: dict[str, float] = field(default_factory=dict)
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wall: float = 0.0


class _ObjWriter:
    """One OBJ per board, vertices repeated per face as PartNet's exports have them."""

    def __init__(self, folder: Path, norm: float):
        self.folder, self.norm, self.count = folder, norm, 0

    def write(self, vertices: np.ndarray, faces: np.ndarray, extra: str = "", uv: np.ndarray | None = None,
              material: str | None = None) -> str:
        name = f"original-{self.count}.obj"
        self.count += 1
        lines = [f"mtllib {Path(material).name}", f"usemtl {Path(material).stem}"] if material else []
        k = 0
        body = []
        for f in faces:
            for i in f:
                lines.append("v " + " ".join(f"{c / self.norm:.7f}" for c in vertices[i]))
                if uv is not None:
                    lines.append(f"vt {uv[i][0]:.6f} {uv[i][1]:.6f}")
            if uv is not None:
                body.append(f"f {k + 1}/{k + 1} {k + 2}/{k + 2} {k + 3}/{k + 3}")
            else:
                body.append(f"f {k + 1} {k + 2} {k + 3}")
            k += 3
        (self.folder / name).write_text("\n".join(lines + body) + "\n" + extra)
        return f"textured_objs/{name}"


def _board(lo, hi) -> tuple[np.ndarray, np.ndarray, float]:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return _box_corners(lo, hi), BOX_FACES.copy(), float(np.prod(hi - lo))


def _door_and_knob(add, folder: Path, xs: tuple[float, float, float], t: float, W: float,
                   zs: tuple[float, float]) -> np.ndarray:
    """The door (a UV-textured board across the upper opening, its texture written under ``images/``) and
    its knob; returns the knob's centre (3,) in metres. ``xs``: the body's x0, x1 and front y0."""
    x0, x1, y0 = xs
    dz0, dz1 = zs
    # Door: one board across the upper opening, UV-textured, hinged 12 mm inside its left (-x)
    # edge as PartNet's approximate hinges are: that edge sweeps through the side panel.
    dlo, dhi = np.array([x0 + t - 0.012, y0 - t, dz0]), np.array([x1 - t, y0, dz1])
    v, f, vol = _board(dlo, dhi)
    uv = np.column_stack([(v[:, 0] - x0) / W, (v[:, 2] - dz0) / (dz1 - dz0)])
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[..., 0] = np.linspace(90, 200, 64, dtype=np.uint8)[None, :]
    tex[..., 1] = 120
    tex[::8] = (40, 30, 20)  # wood grain stripes
    write_png(folder / "images" / "texture_0.png", tex)
    (folder / "textured_objs" / "door.mtl").write_text(
        "newmtl door\nKa 1 1 1\nKd 1 1 1\nmap_Kd ../images/texture_0.png\n")
    add("link_door", v, f, vol, uv=uv, material="door.mtl")
    # Knob: a small closed cylinder on the door's front, turning about the door's normal.
    knob_c = np.array([x1 - t - 0.06, y0 - t, 0.5 * (dz0 + dz1)])
    ang = np.linspace(0, 2 * np.pi, 13)[:-1]
    r, L = 0.015, 0.025
    ring = np.column_stack([r * np.cos(ang), np.zeros_like(ang), r * np.sin(ang)])
    kv = np.vstack([ring + knob_c, ring + knob_c - [0, L, 0], [knob_c, knob_c - [0, L, 0]]])
    n = len(ang)
    kf = []
    for i in range(n):
        j = (i + 1) % n
        kf += [[i, j, n + j], [i, n + j, n + i], [2 * n, j, i], [2 * n + 1, n + i, n + j]]
    add("link_knob", kv, np.array(kf), 0.5 * n * r * r * np.sin(2 * np.pi / n) * L)  # a 12-gon prism
    return knob_c


def _cabinet_urdf(visuals: dict[str, list[str]], hinge: np.ndarray, knob_c: np.ndarray, slide: np.ndarray,
                  travel: float, norm: float) -> str:
    """The cabinet's mobility.urdf: fixed body frames (PartNet's rotated frame pair), the door's hinge,
    the knob's continuous joint and the drawer's slide of ``travel`` metres; lengths / ``norm``."""
    def visual_xml(link, offset):
        o = " ".join(f"{-c / norm:.7f}" for c in offset)
        return "".join(f'    <visual name="{link}-{k}"><origin xyz="{o}"/><geometry><mesh filename="{fn}"/></geometry></visual>\n'
                       f'    <collision><origin xyz="{o}"/><geometry><mesh filename="{fn}"/></geometry></collision>\n'
                       for k, fn in enumerate(visuals[link]))

    s = lambda p: " ".join(f"{c / norm:.7f}" for c in p)  # noqa: E731
    return f"""<?xml version="1.0" ?>
<robot name="partnet_style_cabinet">
  <link name="base"/>
  <link name="link_body">
{visual_xml("link_body", np.zeros(3))}  </link>
  <joint name="joint_body" type="fixed"><origin rpy="0 0 1.570796326794897" xyz="0 0 0"/>
    <child link="link_body_frame"/><parent link="base"/></joint>
  <link name="link_body_frame"/>
  <joint name="joint_body_mesh" type="fixed"><origin rpy="0 0 -1.570796326794897" xyz="0 0 0"/>
    <child link="link_body"/><parent link="link_body_frame"/></joint>
  <link name="link_door">
{visual_xml("link_door", hinge)}  </link>
  <joint name="joint_door" type="revolute"><origin xyz="{s(hinge)}"/><axis xyz="0 0 -1"/>
    <child link="link_door"/><parent link="link_body"/><limit lower="0" upper="1.5707963"/></joint>
  <link name="link_knob">
{visual_xml("link_knob", knob_c)}  </link>
  <joint name="joint_knob" type="continuous"><origin xyz="{s(knob_c - hinge)}"/><axis xyz="0 1 0"/>
    <child link="link_knob"/><parent link="link_door"/></joint>
  <link name="link_drawer">
{visual_xml("link_drawer", slide)}  </link>
  <joint name="joint_drawer" type="prismatic"><origin xyz="{s(slide)}"/><axis xyz="0 -1 0"/>
    <child link="link_drawer"/><parent link="link_body"/><limit lower="0" upper="{travel / norm:.7f}"/></joint>
</robot>
"""


def write_cabinet(folder: str | Path, size=(0.9, 0.5, 1.2), wall: float = 0.018, norm: float = 1.5,
                  seed: int = 0) -> PartnetStyleModel:
    """Write a defective PartNet-style cabinet (body, door with knob, drawer) into ``folder``.

    Args:
        size: outer (width x, depth y, height z) of the body, metres; the front is at -y.
        wall: board thickness, metres.
        norm: the model's lengths are metres / ``norm`` (PartNet-Mobility normalises sizes).
        seed: which faces get flipped.
    """
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    (folder / "textured_objs").mkdir(parents=True, exist_ok=True)
    (folder / "images").mkdir(exist_ok=True)
    W, D, H = size
    t = wall
    obj = _ObjWriter(folder / "textured_objs", norm)
    volume = {"link_body": 0.0, "link_door": 0.0, "link_knob": 0.0, "link_drawer": 0.0}
    visuals: dict[str, list[str]] = {k: [] for k in volume}
    x0, x1, y0, y1 = -W / 2, W / 2, -D / 2, D / 2
    split = H * 0.35  # the drawer below, the door above

    def add(link, v, f, vol, **kw):
        visuals[link].append(obj.write(v, f, **kw))
        volume[link] += vol

    # Body: top, bottom, back, a shelf over the drawer as closed boards (the top flipped in places,
    # the back with a duplicated shard), the two sides as open inside/outside sheets.
    for lo, hi in (((x0, y0, H - t), (x1, y1, H)), ((x0, y0, 0), (x1, y1, t)),
                   ((x0 + t, y1 - t, t), (x1 - t, y1, H - t)), ((x0 + t, y0 + t, split - t / 2), (x1 - t, y1 - t, split + t / 2))):
        v, f, vol = _board(lo, hi)
        flip = rng.uniform(size=len(f)) < 0.3
        f[flip] = f[flip][:, ::-1]
        add("link_body", v, f, vol)
    v, f, _ = _board((x0 + t, y1 - t, t), (x1 - t, y1, H - t))
    visuals["link_body"].append(obj.write(v + 1e-4, f))  # overlapping shard: not extra material
    for xa, xb in ((x0, x0 + t), (x1 - t, x1)):
        for x in (xa, xb):  # each side panel as two one-sided sheets, no edge faces
            quad = np.array([[x, y0, t], [x, y1, t], [x, y1, H - t], [x, y0, H - t]])
            visuals["link_body"].append(obj.write(quad, np.array([[0, 1, 2], [0, 2, 3]])))
        volume["link_body"] += t * D * (H - 2 * t)
    # Defects in one OBJ: a zero-area face, unreferenced vertices and a T-junction (an edge split
    # by a vertex that the neighbouring face does not share).
    v, f, vol = _board((x0 + 0.1, y0 + t, H - 0.06), (x0 + 0.1 + t, y1 - t, H - t))  # a stiffener
    mid = 0.5 * (v[0] + v[1])
    v = np.vstack([v, mid, [[9.0, 9.0, 9.0]]])
    f = np.vstack([f[1:], [[0, 8, 2], [8, 1, 2], [0, 0, 3]]])  # bottom face 0,2,1 split at 8; a zero-area face
    add("link_body", v, f, vol, extra="v 7 7 7\nv 8 8 8\n")

    dz0, dz1 = split + t / 2, H - t
    knob_c = _door_and_knob(add, folder, (x0, x1, y0), t, W, (dz0, dz1))

    # Drawer: an open box of five boards (front, back, sides, bottom) in the lower opening.
    gx, gz = 0.004, 0.004
    ax0, ax1, az0, az1 = x0 + t + gx, x1 - t - gx, t + gz, split - t / 2 - gz
    ay0, ay1 = y0 - t, y1 - t - 0.01
    for lo, hi in (((ax0, ay0, az0), (ax1, ay0 + t, az1)), ((ax0 + t, ay1 - t, az0), (ax1 - t, ay1, az1 - 0.03)),
                   ((ax0, ay0 + t, az0), (ax0 + t, ay1, az1 - 0.03)), ((ax1 - t, ay0 + t, az0), (ax1, ay1, az1 - 0.03)),
                   ((ax0 + t, ay0 + t, az0), (ax1 - t, ay1 - t, az0 + t))):
        v, f, vol = _board(lo, hi)
        add("link_drawer", v, f, vol)

    hinge = np.array([x0 + t, y0 - t, dz0])
    slide = np.array([0.0, ay0, az0])
    urdf = folder / "mobility.urdf"
    urdf.write_text(_cabinet_urdf(visuals, hinge, knob_c, slide, 0.8 * D, norm))
    return PartnetStyleModel(urdf=urdf, scale=norm, solid_volume=volume, size=(W, D, H), wall=t)
