"""USD: usd-core's validators and UsdPhysics parser, and NVIDIA newton (on warp) as the physics engine.

newton's XPBD solver keeps hard joint limits; it is a maximal-coordinate solver, so bodies can
drift off their joints, which the rollout measures. newton accepts joint frames that disagree
with the authored body transforms without a word (ENVIRONMENT.md), so :func:`authored_poses`
lets the checks compare FK at q = 0 with what the file says.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sim_tests.simulator import SHAKE_ANGULAR, SHAKE_LINEAR, JointInfo, Rollout, Simulator, random_forces
from twin.stdio import captured_stderr

TIMESTEP = 0.002


def usd_static_report(path: Path) -> dict:
    """usd-core's view: validator errors and what UsdPhysics finds (articulations, bodies, joints)."""
    from pxr import Usd, UsdPhysics, UsdValidation

    try:
        with captured_stderr() as err:  # usd-core reports a bad layer on stderr and then raises
            stage = Usd.Stage.Open(str(path))
    except Exception:  # noqa: BLE001 - pxr raises its own Tf error types
        stage = None
    if stage is None:
        why = " ".join(ln.strip() for ln in err["text"].splitlines() if ln.strip())[-200:]
        raise ValueError(f"usd-core cannot open {path.name}" + (f": {why}" if why else ""))
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    errors = [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage)
              if e.GetType() in (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn)]
    loader = getattr(UsdPhysics, "LoadUsdPhysicsFromRange")
    with captured_stderr():
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            parsed = loader(stage, ["/"])
    found = {str(k): [str(p) for p in v[0]] for k, v in parsed.items()}
    return {"errors": errors, "parsed": found, "stage": stage}


def authored_poses(stage) -> dict[str, np.ndarray]:
    """World (4,4) transform of every RigidBodyAPI prim as authored, by prim name."""
    from pxr import Usd, UsdGeom, UsdPhysics

    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    out = {}
    for prim in stage.Traverse():
        if prim.HasAPI(UsdPhysics.RigidBodyAPI):
            M = np.array(cache.GetLocalToWorldTransform(prim), dtype=float).T  # Gf is row-vector convention
            out[prim.GetName()] = M
    return out


def visual_points_local(stage) -> dict[str, np.ndarray]:
    """(N,3) points of each rigid body's non-guide meshes, in the body frame, by body prim name."""
    from pxr import Usd, UsdGeom, UsdPhysics

    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    out: dict[str, list[np.ndarray]] = {}
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh) or UsdGeom.Imageable(prim).ComputePurpose() == UsdGeom.Tokens.guide:
            continue
        body = prim.GetParent()
        while body and not body.HasAPI(UsdPhysics.RigidBodyAPI):
            body = body.GetParent()
        if not body:
            continue
        pts = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), float)
        rel = np.array(cache.ComputeRelativeTransform(prim, body)[0], dtype=float).T
        out.setdefault(body.GetName(), []).append(pts @ rel[:3, :3].T + rel[:3, 3])
    return {k: np.vstack(v) for k, v in out.items()}


def _tf(row) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(row[3:7]).as_matrix()
    T[:3, 3] = row[:3]
    return T


class NewtonSim(Simulator):
    name = "newton/usd"

    def __init__(self, path: Path, stage=None):
        import warp as wp

        # Kernel-compilation timings and init banners are not for the user's terminal; errors still are.
        wp.config.log_level = getattr(wp, "LOG_ERROR", 40)
        wp.config.quiet = True
        with captured_stderr():  # the native library warns on stderr when no CUDA driver is found
            wp.init()
            import newton
        self.newton, self.wp = newton, wp
        builder = newton.ModelBuilder()
        with captured_stderr():
            builder.add_usd(str(path))
            self.model = builder.finalize(device="cpu")
        m = self.model
        if m.body_count == 0 or m.joint_count == 0:
            raise ValueError("newton finds no rigid body or joint in the stage")
        self._bodies = [k.rsplit("/", 1)[-1] for k in m.body_label]
        self._joint_names = [k.rsplit("/", 1)[-1] for k in m.joint_label]
        self.jt = m.joint_type.numpy()
        self.q_start = m.joint_q_start.numpy()
        self.qd_start = m.joint_qd_start.numpy()
        self.parent = m.joint_parent.numpy()
        self.child = m.joint_child.numpy()
        self.stage = stage
        self._local_pts = visual_points_local(stage) if stage is not None else {}

    def bodies(self) -> list[str]:
        return list(self._bodies)

    def _kind(self, t: int) -> str:
        J = self.newton.JointType
        return {int(J.REVOLUTE): "revolute", int(J.PRISMATIC): "prismatic", int(J.FIXED): "fixed"}.get(int(t), "other")

    def _body_q(self, config: dict[str, float]) -> np.ndarray:
        m, wp = self.model, self.wp
        q = np.zeros(m.joint_coord_count, np.float32)
        for j, name in enumerate(self._joint_names):
            if self._kind(self.jt[j]) in ("revolute", "prismatic") and name in config:
                q[self.q_start[j]] = config[name]
        state = m.state()
        state.joint_q.assign(q)
        self.newton.eval_fk(m, state.joint_q, state.joint_qd, state)
        return state.body_q.numpy()

    def link_poses(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        bq = self._body_q(config)
        return {name: _tf(bq[i]) for i, name in enumerate(self._bodies)}

    def joints(self) -> list[JointInfo]:
        m = self.model
        poses = self._body_q({})
        xp = m.joint_X_p.numpy()
        axes = m.joint_axis.numpy()
        lo, hi = m.joint_limit_lower.numpy(), m.joint_limit_upper.numpy()
        eff = m.joint_effort_limit.numpy() if hasattr(m, "joint_effort_limit") else None
        out = []
        for j, name in enumerate(self._joint_names):
            kind = self._kind(self.jt[j])
            par = "" if self.parent[j] < 0 else self._bodies[self.parent[j]]
            Tp = np.eye(4) if self.parent[j] < 0 else _tf(poses[self.parent[j]])
            if kind in ("revolute", "prismatic"):
                d = self.qd_start[j]
                axis = Tp[:3, :3] @ _tf(xp[j])[:3, :3] @ axes[d]
                out.append(JointInfo(name, kind, par, self._bodies[self.child[j]], axis, float(lo[d]), float(hi[d]),
                                     None if eff is None else float(eff[d])))
            else:
                out.append(JointInfo(name, kind, par, self._bodies[self.child[j]], np.zeros(3), 0.0, 0.0))
        return out

    def visual_points(self, config: dict[str, float]) -> dict[str, np.ndarray] | None:
        if not self._local_pts:
            return None
        poses = self.link_poses(config)
        return {b: pts @ poses[b][:3, :3].T + poses[b][:3, 3] for b, pts in self._local_pts.items() if b in poses}

    def mass_properties(self) -> dict[str, tuple[float, np.ndarray]]:
        m = self.model
        masses, inertias = m.body_mass.numpy(), m.body_inertia.numpy()
        return {b: (float(masses[i]), np.linalg.eigvalsh(inertias[i])) for i, b in enumerate(self._bodies)}

    def rollout(self, start: dict[str, float], seconds: float, seed: int) -> Rollout:
        newton, wp, m = self.newton, self.wp, self.model
        s0, s1, ctrl = m.state(), m.state(), m.control()
        q = np.zeros(m.joint_coord_count, np.float32)
        movable = [j for j in range(len(self._joint_names)) if self._kind(self.jt[j]) in ("revolute", "prismatic")]
        for j in movable:
            q[self.q_start[j]] = start.get(self._joint_names[j], 0.0)
        s0.joint_q.assign(q)
        newton.eval_fk(m, s0.joint_q, s0.joint_qd, s0)
        solver = newton.solvers.SolverXPBD(m, iterations=10)
        pipe = newton.CollisionPipeline(m)
        contacts = pipe.contacts()
        steps = max(1, int(round(seconds / TIMESTEP)))
        noise = random_forces(np.random.default_rng(seed), steps, len(movable))
        masses = m.body_mass.numpy()
        inertias = m.body_inertia.numpy()
        scale = np.array([masses[self.child[j]] * SHAKE_LINEAR if self._kind(self.jt[j]) == "prismatic"
                          else (float(np.linalg.eigvalsh(inertias[self.child[j]]).max()) + masses[self.child[j]] * 0.01)
                          * SHAKE_ANGULAR for j in movable])
        lo, hi = m.joint_limit_lower.numpy(), m.joint_limit_upper.numpy()
        f = np.zeros(m.joint_dof_count, np.float32)
        jq, jqd = wp.zeros_like(s0.joint_q), wp.zeros_like(s0.joint_qd)
        fk_state = m.state()
        worst_lim, worst_joint, max_speed, drift, finite = 0.0, "", 0.0, 0.0, True
        t0 = time.perf_counter()
        for k in range(steps):
            for idx, j in enumerate(movable):
                f[self.qd_start[j]] = noise[k, idx] * scale[idx]
            ctrl.joint_f.assign(f)
            pipe.collide(s0, contacts)
            solver.step(s0, s1, ctrl, contacts, TIMESTEP)
            s0, s1 = s1, s0
            if k % 10 == 0 or k == steps - 1:
                bq, bqd = s0.body_q.numpy(), s0.body_qd.numpy()
                if not (np.all(np.isfinite(bq)) and np.all(np.isfinite(bqd))):
                    finite = False
                    break
                newton.eval_ik(m, s0, jq, jqd)
                qn = jq.numpy()
                for j in movable:
                    d = self.qd_start[j]
                    v = max(qn[self.q_start[j]] - hi[d], lo[d] - qn[self.q_start[j]], 0.0)
                    if v > worst_lim:
                        worst_lim, worst_joint = float(v), self._joint_names[j]
                # Maximal coordinates: where do the joints say the bodies are, and where are they?
                fk_state.joint_q.assign(qn)
                newton.eval_fk(m, fk_state.joint_q, fk_state.joint_qd, fk_state)
                drift = max(drift, float(np.abs(fk_state.body_q.numpy()[:, :3] - bq[:, :3]).max()))
                max_speed = max(max_speed, float(np.linalg.norm(bqd[:, :3], axis=1).max()))
        return Rollout(finite=finite, limit_violation=(worst_lim, worst_joint), max_speed=max_speed, drift=drift,
                       energy_scale=max(float(masses.sum()) * 9.81 * 0.5, 1e-3), seconds=time.perf_counter() - t0)
