"""yourdfpy adapter: URDF parsing, mesh references and forward kinematics (no dynamics)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim_tests.simulator import JointInfo, Simulator


class YourdfpySim(Simulator):
    name = "yourdfpy/urdf"

    def __init__(self, path: Path):
        import yourdfpy

        self.path = Path(path)
        self.urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False,
                                       build_collision_scene_graph=False)
        self.valid = bool(self.urdf.validate())
        self.files_ok = bool(self.urdf.validate_filenames())

    def bodies(self) -> list[str]:
        return list(self.urdf.link_map)

    def joints(self) -> list[JointInfo]:
        u = self.urdf
        poses = self.link_poses({})
        out = []
        for name, j in u.joint_map.items():
            kind = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic",
                    "fixed": "fixed"}.get(j.type, "other")
            axis = np.zeros(3) if j.axis is None or kind == "fixed" else poses[j.child][:3, :3] @ np.asarray(j.axis, float)
            lo = j.limit.lower if j.limit is not None and j.limit.lower is not None else 0.0
            hi = j.limit.upper if j.limit is not None and j.limit.upper is not None else 0.0
            eff = j.limit.effort if j.limit is not None else None
            out.append(JointInfo(name, kind, j.parent, j.child, axis, float(lo), float(hi), eff))
        return out

    def link_poses(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        u = self.urdf
        cfg = {n: float(config.get(n, 0.0)) for n in u.actuated_joint_names}
        u.update_cfg(cfg)
        return {name: np.asarray(u.get_transform(frame_to=name, frame_from=u.base_link)) for name in u.link_map}

    def visual_points(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        import trimesh

        poses = self.link_poses(config)
        out: dict[str, list[np.ndarray]] = {}
        for name, link in self.urdf.link_map.items():
            for vis in link.visuals:
                if vis.geometry is None or vis.geometry.mesh is None:
                    continue
                f = self.path.parent / vis.geometry.mesh.filename
                m = trimesh.load(f, force="mesh", process=False)
                T = poses[name] @ (vis.origin if vis.origin is not None else np.eye(4))
                out.setdefault(name, []).append(m.vertices @ T[:3, :3].T + T[:3, 3])
        return {k: np.vstack(v) for k, v in out.items()}
