"""Read a URDF (e.g. a PartNet-Mobility model) into a :class:`twin.model.Twin`.

Links joined by fixed joints become one part; revolute, continuous and prismatic joints become
twin joints with their axes in the world frame at the URDF's zero configuration. Untrusted input is
treated as such: XML with a DOCTYPE or entity declarations is refused, and mesh paths must stay
inside the URDF's folder.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from twin.errors import AssetError
from twin.meshes import repaired
from twin.model import Joint, Part, Twin
from twin.names import name_from

_SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
# A continuous joint (a knob) becomes a revolute one limited to this either way (rad): the twin has
# no unlimited joint, and a limit at +-pi sits where a wrapped joint angle jumps, which newton's
# XPBD cannot hold (a knob limited to +-pi spun through it under the validator's pushes).
CONTINUOUS_LIMIT = math.radians(170.0)


def read_xml_safely(path: Path) -> ET.Element:
    """Parse XML that carries no DOCTYPE / entity declarations (no entity expansion, no network)."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise AssetError(path, f"cannot read: {exc}") from None
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.IGNORECASE):
        raise AssetError(path, "XML with DOCTYPE or ENTITY declarations is refused (entity expansion is unsafe)")
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise AssetError(path, f"not well-formed XML: {exc}") from None


def _floats(el: ET.Element | None, attr: str, n: int, default: list[float], path: Path, where: str) -> np.ndarray:
    if el is None or el.get(attr) is None:
        return np.asarray(default, float)
    try:
        vals = [float(x) for x in el.get(attr).split()]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise AssetError(path, f"expected {n} numbers, got {el.get(attr)!r}", f"{where}@{attr}")
    return np.asarray(vals, float)


def _float(el: ET.Element, attr: str, default: float, path: Path, where: str) -> float:
    return float(_floats(el, attr, 1, [default], path, where)[0])


def _color(el: ET.Element, path: Path, where: str) -> np.ndarray:
    """``<color rgba="r g b a"/>``: four numbers in [0, 1]."""
    rgba = _floats(el, "rgba", 4, [0.7, 0.7, 0.7, 1.0], path, where)
    if np.any(rgba < 0) or np.any(rgba > 1):
        raise AssetError(path, f"expected 4 numbers in [0, 1], got {el.get('rgba')!r}", f"{where}@rgba")
    return rgba


def _origin(el: ET.Element, path: Path, where: str) -> np.ndarray:
    o = el.find("origin")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", _floats(o, "rpy", 3, [0, 0, 0], path, where + "/origin")).as_matrix()
    T[:3, 3] = _floats(o, "xyz", 3, [0, 0, 0], path, where + "/origin")
    return T


def resolve_mesh_path(urdf: Path, filename: str) -> Path:
    """A mesh path from a URDF, resolved inside the URDF's folder; anything escaping it is refused."""
    root = urdf.parent.resolve()
    rel = filename
    if rel.startswith("package://"):
        rel = rel[len("package://"):].split("/", 1)[-1]
    elif rel.startswith("file://"):
        rel = rel[len("file://"):]
    p = Path(rel)
    cand = (p if p.is_absolute() else root / p).resolve()
    if not cand.is_relative_to(root):
        raise AssetError(urdf, f"mesh path {filename!r} points outside the asset folder {root}", "mesh@filename")
    if not cand.is_file():
        raise AssetError(urdf, f"mesh file {cand} does not exist", "mesh@filename")
    return cand


def _geometry_mesh(urdf: Path, geom: ET.Element, where: str) -> trimesh.Trimesh | None:
    child = next(iter(geom), None)
    if child is None:
        return None
    if child.tag == "mesh":
        fn = child.get("filename")
        if not fn:
            raise AssetError(urdf, "mesh without a filename", where + "/mesh@filename")
        mesh_path = resolve_mesh_path(urdf, fn)
        try:
            loaded = trimesh.load(mesh_path, force="mesh")
        except Exception as exc:  # noqa: BLE001
            raise AssetError(mesh_path, f"cannot read mesh: {exc}") from None
        m = loaded if isinstance(loaded, trimesh.Trimesh) else None
        if m is None or len(m.faces) == 0:
            raise AssetError(mesh_path, "mesh has no triangles")
        scale = _floats(child, "scale", 3, [1, 1, 1], urdf, where + "/mesh")
        m = m.copy()
        if hasattr(m.visual, "to_color"):
            try:
                m.visual = m.visual.to_color()
            except Exception:  # noqa: BLE001 - textures that cannot be sampled keep trimesh's default colour
                pass
        m.apply_scale(scale) if np.allclose(scale, scale[0]) else m.apply_transform(np.diag([*scale, 1.0]))
        return m
    if child.tag == "box":
        return trimesh.creation.box(extents=_floats(child, "size", 3, [0, 0, 0], urdf, where + "/box"))
    if child.tag == "cylinder":
        r, length = _float(child, "radius", 0.0, urdf, where + "/cylinder"), _float(child, "length", 0.0, urdf, where + "/cylinder")
        return trimesh.creation.cylinder(radius=r, height=length, sections=32)
    if child.tag == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=_float(child, "radius", 0.0, urdf, where + "/sphere"))
    raise AssetError(urdf, f"unsupported geometry <{child.tag}>", where)


def _rgba(el: ET.Element, materials: dict[str, np.ndarray], path: Path, where: str) -> np.ndarray | None:
    mat = el.find("material")
    if mat is None:
        return None
    col = mat.find("color")
    if col is not None and col.get("rgba"):
        return _color(col, path, where + "/material/color")
    return materials.get(mat.get("name", ""))


def _elements(root_el: ET.Element, path: Path):
    """``(materials, links, joints)``: named colours (rgba [4]), link elements by name, and per joint
    ``(element, type, parent link, child link, where)``; a bad element raises naming it."""
    materials = {}
    for m in root_el.findall("material"):
        c = m.find("color")
        if c is not None and c.get("rgba"):
            materials[m.get("name", "")] = _color(c, path, f"material[{m.get('name', '')}]/color")
    links = {}
    for i, lk in enumerate(root_el.findall("link")):
        name = lk.get("name")
        if not name:
            raise AssetError(path, "link without a name", f"link[{i}]@name")
        links[name] = lk
    if not links:
        raise AssetError(path, "no <link> elements")
    joints = []
    for i, jt in enumerate(root_el.findall("joint")):
        where = f"joint[{jt.get('name', i)}]"
        jtype = jt.get("type")
        if jtype not in _SUPPORTED:
            raise AssetError(path, f"joint type {jtype!r} is not supported; expected one of {', '.join(_SUPPORTED)}",
                             where + "@type")
        parent, child = jt.find("parent"), jt.find("child")
        if parent is None or child is None or parent.get("link") not in links or child.get("link") not in links:
            raise AssetError(path, "parent/child must name existing links", where)
        joints.append((jt, jtype, parent.get("link"), child.get("link"), where))
    return materials, links, joints


def _link_frames(root: str, joints, path: Path) -> dict[str, np.ndarray]:
    """Forward kinematics at q = 0: the world (4, 4) transform of every link frame."""
    world = {root: np.eye(4)}
    pending = list(joints)
    while pending:
        progressed = False
        for item in list(pending):
            jt, jtype, parent, child, where = item
            if parent in world:
                world[child] = world[parent] @ _origin(jt, path, where)
                pending.remove(item)
                progressed = True
        if not progressed:
            raise AssetError(path, "the joints do not form a tree from the root link")
    return world


def _part_mesh(g: str, members: list[str], links, world, materials, path: Path, scale: float) -> trimesh.Trimesh:
    """One part's mesh: the visual (else collision) geometry of its links, posed, coloured, merged, repaired
    and scaled to metres."""
    meshes = []
    for n in members:
        lk = links[n]
        elems = lk.findall("visual") or lk.findall("collision")
        for k, el in enumerate(elems):
            geom = el.find("geometry")
            if geom is None:
                continue
            m = _geometry_mesh(path, geom, f"link[{n}]/{el.tag}[{k}]/geometry")
            if m is None:
                continue
            m.apply_transform(world[n] @ _origin(el, path, f"link[{n}]/{el.tag}[{k}]"))
            rgba = _rgba(el, materials, path, f"link[{n}]/{el.tag}[{k}]")
            if rgba is not None:
                m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.tile((rgba * 255).astype(np.uint8),
                                                                                 (len(m.vertices), 1)))
            meshes.append(m)
    if not meshes:
        raise AssetError(path, f"link {g!r} (and the links fixed to it) has no visual or collision geometry")
    mesh = repaired(trimesh.util.concatenate(meshes))
    mesh.apply_scale(scale)
    if len(mesh.faces) == 0:
        raise AssetError(path, f"link {g!r} (and the links fixed to it): its meshes have no non-degenerate triangle")
    return mesh


def _joint_axis_limits(jt: ET.Element, jtype: str, Tw: np.ndarray, path: Path, where: str):
    """``(axis (3,) in the world frame, lower, upper)`` of a movable joint whose frame is ``Tw`` at q = 0
    (limits in the URDF's units; continuous joints get +-CONTINUOUS_LIMIT)."""
    axis_local = _floats(jt.find("axis"), "xyz", 3, [1, 0, 0], path, where + "/axis")
    n = np.linalg.norm(axis_local)
    if n < 1e-9:
        raise AssetError(path, "joint axis is zero", where + "/axis@xyz")
    axis = Tw[:3, :3] @ (axis_local / n)
    lim = jt.find("limit")
    if jtype == "continuous":
        lower, upper = -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT
    else:
        if lim is None:
            raise AssetError(path, "revolute/prismatic joint without <limit>", where + "/limit")
        lower, upper = _float(lim, "lower", 0.0, path, where + "/limit"), _float(lim, "upper", 0.0, path, where + "/limit")
        if lower > upper:
            raise AssetError(path, f"lower {lower:g} > upper {upper:g}", where + "/limit")
    return axis, lower, upper


def load_urdf(path: str | Path, scale: float = 1.0) -> Twin:
    """Read a URDF into a twin at the URDF's zero configuration (fixed base at its root link).

    ``scale`` multiplies every length (meshes, joint origins, prismatic limits): dataset models
    are size-normalised (PartNet-Mobility's fit a unit box), not in metres. Each part's meshes are
    merged and repaired (:func:`twin.meshes.repaired`).
    """
    path = Path(path)
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise AssetError(path, f"scale must be a positive number, got {scale!r}", "--scale")
    if not path.is_file():
        raise AssetError(path, "no such URDF file")
    root_el = read_xml_safely(path)
    if root_el.tag != "robot":
        raise AssetError(path, f"root element is <{root_el.tag}>, expected <robot>")
    materials, links, joints = _elements(root_el, path)
    children = {c for _, _, _, c, _ in joints}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise AssetError(path, f"expected one root link, found {roots}")
    world = _link_frames(roots[0], joints, path)
    # Fixed joints merge links into parts (union-find towards the parent).
    group = {n: n for n in links}

    def top(n):
        while group[n] != n:
            n = group[n]
        return n

    for jt, jtype, parent, child, _ in joints:
        if jtype == "fixed":
            group[child] = parent
    part_links: dict[str, list[str]] = {}
    for n in links:
        part_links.setdefault(top(n), []).append(n)
    names = {g: name_from(g, f"link_{i}") for i, g in enumerate(part_links)}
    parts = []
    for label, (g, members) in enumerate(part_links.items()):
        mesh = _part_mesh(g, members, links, world, materials, path, scale)
        vc = getattr(mesh.visual, "vertex_colors", None)
        color = tuple(float(c) for c in (np.asarray(vc)[:, :3].mean(0) / 255.0)) if vc is not None and len(vc) else (0.7, 0.7, 0.7)
        parts.append(Part(name=names[g], mesh=f"meshes/{names[g]}.ply", color=color, label=label, trimesh=mesh))
    tjoints = []
    for jt, jtype, parent, child, where in joints:
        if jtype == "fixed":
            continue
        # the joint frame is the child link frame at q = 0
        axis, lower, upper = _joint_axis_limits(jt, jtype, world[child], path, where)
        tjoints.append(Joint(name=name_from(jt.get("name", ""), f"joint_{len(tjoints)}"),
                             type="revolute" if jtype in ("revolute", "continuous") else "prismatic",
                             parent=names[top(parent)], child=names[top(child)], origin=scale * world[child][:3, 3],
                             axis=axis, lower=lower * (scale if jtype == "prismatic" else 1.0),
                             upper=upper * (scale if jtype == "prismatic" else 1.0)))
    twin = Twin(name=name_from(root_el.get("name", path.stem), "asset"),
                parts=parts, joints=tjoints, canonical_state="rest",
                provenance={"source": "urdf", "path": str(path), "scale": float(scale)})
    twin.validate(path)
    return twin
