"""MuJoCo adapter: MJCF or URDF (MuJoCo's own URDF importer)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sim_tests.simulator import SHAKE_ANGULAR, SHAKE_LINEAR, JointInfo, Rollout, Simulator, random_forces, shortfall
from twin.stdio import captured_stderr, no_mujoco_log


class MujocoSim(Simulator):
    def __init__(self, path: Path, kind: str):
        import mujoco

        no_mujoco_log()
        self.mj = mujoco
        self.path = Path(path)
        self.name = f"mujoco/{kind}"
        with captured_stderr() as err:
            self.model = mujoco.MjModel.from_xml_path(str(self.path))
        self.compile_warnings = [ln.strip() for ln in err["text"].splitlines() if "warning" in ln.lower()]
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._body_names = [m.body(i).name for i in range(1, m.nbody)]
        self._visual = [g for g in range(m.ngeom) if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0]
        self._collision = [g for g in range(m.ngeom) if g not in set(self._visual)]

    # ------------------------------------------------------------------ structure
    def bodies(self) -> list[str]:
        return list(self._body_names)

    def joints(self) -> list[JointInfo]:
        m, d, mj = self.model, self.data, self.mj
        d.qpos[:] = 0
        mj.mj_kinematics(m, d)
        out = []
        jointed = set()
        for j in range(m.njnt):
            b = m.jnt_bodyid[j]
            jointed.add(b)
            kind = {int(mj.mjtJoint.mjJNT_HINGE): "revolute", int(mj.mjtJoint.mjJNT_SLIDE): "prismatic"}.get(
                int(m.jnt_type[j]), "other")
            lo, hi = (m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf))
            eff = float(m.jnt_actfrcrange[j][1]) if m.jnt_actfrclimited[j] else None
            out.append(JointInfo(m.joint(j).name, kind, m.body(m.body_parentid[b]).name, m.body(b).name,
                                 d.xaxis[j].copy(), float(lo), float(hi), eff, d.xanchor[j].copy()))
        for b in range(1, m.nbody):
            if b not in jointed and m.body_parentid[b] != 0:
                out.append(JointInfo(f"fixed:{m.body(b).name}", "fixed", m.body(m.body_parentid[b]).name,
                                     m.body(b).name, np.zeros(3), 0.0, 0.0))
        return out

    def _set(self, config: dict[str, float]) -> None:
        m, d = self.model, self.data
        d.qpos[:] = 0
        d.qvel[:] = 0
        for name, q in config.items():
            jid = self.mj.mj_name2id(m, self.mj.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                d.qpos[m.jnt_qposadr[jid]] = q

    def link_poses(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        self._set(config)
        self.mj.mj_kinematics(self.model, self.data)
        out = {}
        for i, name in enumerate(self._body_names, start=1):
            T = np.eye(4)
            T[:3, :3] = self.data.xmat[i].reshape(3, 3)
            T[:3, 3] = self.data.xpos[i]
            out[name] = T
        return out

    def visual_points(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        self._set(config)
        self.mj.mj_kinematics(self.model, self.data)
        m, d = self.model, self.data
        pts: dict[str, list[np.ndarray]] = {}
        for g in self._visual:
            mid = m.geom_dataid[g]
            if m.geom_type[g] != self.mj.mjtGeom.mjGEOM_MESH or mid < 0:
                continue
            v = m.mesh_vert[m.mesh_vertadr[mid]: m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            w = v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            pts.setdefault(m.body(m.geom_bodyid[g]).name, []).append(w)
        return {k: np.vstack(v) for k, v in pts.items()}

    def visual_meshes(self, config: dict[str, float]):
        """World-space visual meshes (trimesh) at ``config``, one per visual mesh geom."""
        return [mesh for _, mesh in self.body_visual_meshes(config)]

    def body_visual_meshes(self, config: dict[str, float]):
        """``(body name, world-space trimesh)`` of every visual mesh geom at ``config``."""
        import trimesh

        self._set(config)
        self.mj.mj_kinematics(self.model, self.data)
        m, d = self.model, self.data
        out = []
        for g in self._visual:
            mid = m.geom_dataid[g]
            if m.geom_type[g] != self.mj.mjtGeom.mjGEOM_MESH or mid < 0:
                continue
            v = m.mesh_vert[m.mesh_vertadr[mid]: m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            f = m.mesh_face[m.mesh_faceadr[mid]: m.mesh_faceadr[mid] + m.mesh_facenum[mid]]
            out.append((m.body(m.geom_bodyid[g]).name,
                        trimesh.Trimesh(v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g], f, process=False)))
        return out

    def collides(self, a: str, b: str) -> bool:
        """MuJoCo's own body-pair filters: same weld, parent-child (unless the parent is the world), exclusions."""
        m, mj = self.model, self.mj
        ia, ib = m.body(a).id, m.body(b).id
        wa, wb = m.body_weldid[ia], m.body_weldid[ib]
        if wa == wb:
            return False
        pa, pb = m.body_weldid[m.body_parentid[wa]], m.body_weldid[m.body_parentid[wb]]
        if not (m.opt.disableflags & mj.mjtDisableBit.mjDSBL_FILTERPARENT) and wa and wb and (wa == pb or wb == pa):
            return False
        sig = {(int(x) >> 16, int(x) & 0xFFFF) for x in m.exclude_signature}
        if (min(ia, ib), max(ia, ib)) in sig:
            return False
        ga = [g for g in self._collision if m.geom_bodyid[g] == ia]
        gb = [g for g in self._collision if m.geom_bodyid[g] == ib]
        return any((m.geom_contype[x] & m.geom_conaffinity[y]) or (m.geom_contype[y] & m.geom_conaffinity[x])
                   for x in ga for y in gb)

    def collision_pieces(self) -> dict[str, int]:
        m = self.model
        out = {b: 0 for b in self._body_names}
        for g in self._collision:
            if m.geom_bodyid[g] > 0:
                out[m.body(m.geom_bodyid[g]).name] += 1
        return out

    def mass_properties(self) -> dict[str, tuple[float, np.ndarray]]:
        m = self.model
        return {m.body(i).name: (float(m.body_mass[i]), m.body_inertia[i].copy()) for i in range(1, m.nbody)}

    # ------------------------------------------------------------------ dynamics
    def _data_at(self, start: dict[str, float]):
        """Fresh MjData at joint values ``start`` (missing: 0), at rest; the shared one is left alone."""
        mj, m = self.mj, self.model
        d = mj.MjData(m)
        for name, q in start.items():
            jid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                d.qpos[m.jnt_qposadr[jid]] = q
        return d

    def rollout(self, start: dict[str, float], seconds: float, seed: int) -> Rollout:
        mj, m = self.mj, self.model
        m.opt.enableflags |= mj.mjtEnableBit.mjENBL_ENERGY
        d = self._data_at(start)
        mj.mj_forward(m, d)
        steps = max(1, int(round(seconds / m.opt.timestep)))
        rng = np.random.default_rng(seed)
        noise = random_forces(rng, steps, m.nv)
        # Scale the push of each dof by its effective inertia so light and heavy parts get alike accelerations.
        diag = 1.0 / np.maximum(m.dof_invweight0, 1e-12)
        is_slide = np.array([m.jnt_type[m.dof_jntid[i]] == mj.mjtJoint.mjJNT_SLIDE for i in range(m.nv)])
        scale = diag * np.where(is_slide, SHAKE_LINEAR, SHAKE_ANGULAR)
        e0 = float(d.energy[0] + d.energy[1])
        work = 0.0
        worst_gain, worst_lim, worst_lim_joint, max_speed, finite = 0.0, 0.0, "", 0.0, True
        limited = [j for j in range(m.njnt) if m.jnt_limited[j]]
        vel = np.zeros(6)
        t0 = time.perf_counter()
        for k in range(steps):
            d.qfrc_applied[:] = noise[k] * scale
            work += float(d.qfrc_applied @ d.qvel) * m.opt.timestep
            mj.mj_step(m, d)
            if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
                finite = False
                break
            worst_gain = max(worst_gain, float(d.energy[0] + d.energy[1]) - e0 - work)
            for j in limited:
                q = d.qpos[m.jnt_qposadr[j]]
                lo, hi = m.jnt_range[j]
                v = max(q - hi, lo - q, 0.0)
                if v > worst_lim:
                    worst_lim, worst_lim_joint = float(v), m.joint(j).name
            if k % 10 == 0:
                for b in range(1, m.nbody):
                    mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_BODY, b, vel, 0)
                    max_speed = max(max_speed, float(np.linalg.norm(vel[3:])))
        warnings = {mj.mjtWarning(i).name: int(d.warning[i].number) for i in range(len(d.warning))
                    if d.warning[i].number > 0}
        total_mass = float(m.body_mass[1:].sum())
        extent = float(np.ptp(d.xpos[1:], axis=0).max()) if m.nbody > 2 else 0.1
        return Rollout(finite=finite, warnings=warnings, limit_violation=(worst_lim, worst_lim_joint),
                       max_speed=max_speed, energy_gain=worst_gain, energy_scale=max(total_mass * 9.81 * max(extent, 0.1), 1e-3),
                       seconds=time.perf_counter() - t0)

    def penetration(self, config: dict[str, float], moving: set[str] | None = None) -> dict[tuple[str, str], float]:
        """Deepest overlap per body pair between collision geoms (every pair, contact filters ignored)."""
        mj, m, d = self.mj, self.model, self.data
        self._set(config)
        mj.mj_kinematics(m, d)
        geoms = self._collision
        out: dict[tuple[str, str], float] = {}
        fromto = np.zeros(6)
        centres = d.geom_xpos[geoms]
        radii = m.geom_rbound[geoms]
        bodies = m.geom_bodyid[geoms]
        moves = np.ones(len(geoms), bool) if moving is None else np.isin(bodies, [m.body(b).id for b in moving])
        for a in range(len(geoms)):
            near = np.nonzero((np.linalg.norm(centres[a + 1:] - centres[a], axis=1) < radii[a + 1:] + radii[a])
                              & (bodies[a + 1:] != bodies[a]) & (moves[a] | moves[a + 1:]))[0] + a + 1
            for b in near:
                dist = mj.mj_geomDistance(m, d, geoms[a], geoms[b], 0.0, fromto)
                if dist < 0:
                    key = tuple(sorted((m.body(bodies[a]).name, m.body(bodies[b]).name)))
                    out[key] = max(out.get(key, 0.0), float(-dist))
        return out

    def contact_depths(self, config: dict[str, float], moving: set[str]) -> dict[tuple[str, str], float]:
        """MuJoCo's own collision pass (its filters and exclusions applied), which is in C."""
        mj, m, d = self.mj, self.model, self.data
        self._set(config)
        mj.mj_fwdPosition(m, d)
        out: dict[tuple[str, str], float] = {}
        for c in d.contact[: d.ncon]:
            if c.dist >= 0:
                continue
            a, b = m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name
            if a in moving or b in moving:
                key = tuple(sorted((a, b)))
                out[key] = max(out.get(key, 0.0), float(-c.dist))
        return out

    def push(self, start: dict[str, float], joint: str, target: float, accel: float, speed: float,
             seconds: float) -> float:
        mj, m = self.mj, self.model
        d = self._data_at(start)
        jid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, joint)
        adr, dof = m.jnt_qposadr[jid], m.jnt_dofadr[jid]
        mj.mj_forward(m, d)
        sign = 1.0 if target >= d.qpos[adr] else -1.0
        full = np.zeros((m.nv, m.nv))
        mj.mj_fullM(m, d, full)
        # Effective inertia includes the armature; the joint's dry friction is added so it does not eat the push.
        drive = sign * (accel * full[dof, dof] + m.dof_frictionloss[dof])

        def step() -> float:
            d.qfrc_applied[:] = 0.0
            # qfrc_bias: gravity (and Coriolis) along the dof
            d.qfrc_applied[dof] = (drive if sign * d.qvel[dof] < speed else 0.0) + d.qfrc_bias[dof]
            mj.mj_step(m, d)
            return float(d.qpos[adr])

        return shortfall(float(d.qpos[adr]), target, max(1, int(round(seconds / m.opt.timestep))), step)
