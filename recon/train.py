"""The soft-to-hard schedule of GaussianArt (section 3.3): warm-up, soft stage, hard stage.

1. Warm-up: canonical state only, RGB-D + part cross-entropy, 3DGS densification.
2. Soft: both states with soft motion; + KNN sparsity on the weights; the position learning rate
   decays exponentially to its minimum; after ``prismatic_check_step`` soft steps a part whose
   rotation is below the threshold is declared prismatic (rotation fixed to the identity).
3. Hard: argmax part assignment, sparsity off, trajectory loss on lifted feature matches.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from recon.camera_pose import camera_move, move_gaussians, remove_world_mean, world_correction
from recon.config import ReconConfig
from recon.correspondence import Matches
from recon.data import TrainView
from recon.gaussians import ArticulatedGaussians
from recon.losses import knn_sparsity, part_cross_entropy, rgbd_loss, trajectory_loss
from recon.motion_init import PartMotion
from recon.rasterizer import rasterize
from twin.geometry import geodesic_angle

Progress = Callable[[int, int, str, float], None]


@dataclass
class TrainLog:
    """Loss curves and events of a run (written to ``train_log.json`` in the twin)."""

    rows: list[dict] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


class Trainer:
    def __init__(self, model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str, other: str,
                 cfg: ReconConfig, extent: float, matches: Matches | None, init_motions: list[PartMotion] | None,
                 seed: int = 0):
        self.model, self.views, self.cfg = model, views, cfg
        self.canonical, self.other = canonical, other
        self.extent = extent
        self.matches = matches
        self.init_motions = init_motions
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator(device="cpu").manual_seed(seed)
        self.log = TrainLog()
        self.step_count = 0
        self._knn = None
        self._make_optimizer()
        self._make_pose_optimizer()

    # ------------------------------------------------------------------ optimiser
    def _make_optimizer(self) -> None:
        m, c = self.model, self.cfg
        groups = [
            {"params": [m.means], "lr": c.lr_position * self.extent, "name": "means"},
            {"params": [m.quats], "lr": c.lr_rotation, "name": "quats"},
            {"params": [m.log_scales], "lr": c.lr_scale, "name": "log_scales"},
            {"params": [m.opacity_logits], "lr": c.lr_opacity, "name": "opacity"},
            {"params": [m.color_logits], "lr": c.lr_color, "name": "color"},
            {"params": [m.weight_logits], "lr": c.lr_weights, "name": "weights"},
            {"params": [m.motion_quats], "lr": c.lr_motion_rotation, "name": "motion_quats"},
            {"params": [m.motion_trans], "lr": c.lr_motion_translation * self.extent, "name": "motion_trans"},
        ]
        self.opt = torch.optim.Adam(groups, eps=1e-15)
        self._groups = {g["name"]: g for g in self.opt.param_groups}

    def _make_pose_optimizer(self) -> None:
        """Per-view camera-side twists (rotation vector, translation), zero = the given pose; their own
        optimiser, so densification (which rebuilds the Gaussians' optimiser) keeps their state."""
        c = self.cfg
        self.pose_rot = {s: torch.zeros(len(v), 3, requires_grad=True) for s, v in self.views.items()}
        self.pose_trans = {s: torch.zeros(len(v), 3, requires_grad=True) for s, v in self.views.items()}
        self.pose_opt = None
        if c.refines_poses:
            self.pose_opt = torch.optim.Adam(
                [{"params": list(self.pose_rot.values()), "lr": c.lr_pose_rotation},
                 {"params": list(self.pose_trans.values()), "lr": c.lr_pose_translation * self.extent}], eps=1e-15)
        self._pose_centre = self.model.means.detach().double().mean(0).cpu().numpy()  # rotations are about the object

    def _pose_of(self, state: str, view: TrainView) -> torch.Tensor | None:
        if self.pose_opt is None or self.step_count < self.cfg.pose_refine_from:
            return None
        return torch.cat([self.pose_rot[state][view.index], self.pose_trans[state][view.index]])

    def _pose_prior(self, xi: torch.Tensor) -> torch.Tensor:
        """Half the squared pose correction in units of its stated std (``pose_sigma_deg``/``_mm``)."""
        rot, mm = self.cfg.pose_sigmas()
        return 0.5 * ((xi[:3] / rot).square().sum() + (xi[3:] / mm).square().sum())

    def _fix_gauge(self, s: str) -> None:
        """A state's corrections together must not move its frame: in the canonical state the Gaussians
        would follow; in the other, the frame between the states is the static part's alignment, which
        a common drift of that state's cameras would trade against the parts' motions."""
        with torch.no_grad():
            xis = torch.cat([self.pose_rot[s], self.pose_trans[s]], 1).double().numpy()
            c2w = np.stack([v.camera.c2w for v in self.views[s]])
            fixed = torch.as_tensor(remove_world_mean(xis, c2w, self._pose_centre), dtype=torch.float32)
            self.pose_rot[s].copy_(fixed[:, :3])
            self.pose_trans[s].copy_(fixed[:, 3:])

    def pose_corrections(self) -> dict[str, np.ndarray]:
        """``[state]`` -> (V,4,4) world-side corrections learned for each training view (identity when off)."""
        out = {}
        for s, vs in self.views.items():
            xis = torch.cat([self.pose_rot[s], self.pose_trans[s]], 1).detach().double().numpy()
            out[s] = np.stack([world_correction(v.camera.c2w, xi) for v, xi in zip(vs, xis)])
        return out

    def _set_position_lr(self, lr: float) -> None:
        self._groups["means"]["lr"] = lr

    # ------------------------------------------------------------------ one step
    def _render(self, view: TrainView, other: bool, mode: str, pose: torch.Tensor | None = None):
        m = self.model
        means, quats = m.posed(other, mode)
        if pose is not None:
            A, q = camera_move(view.viewmat, pose)
            moved_m, moved_q = move_gaussians(means, quats, A, q)
            if other:
                # The other state's camera is told by the static part alone: a moving part's pixels
                # would otherwise move the camera to fit the part's (still wrong) motion.
                still_m, still_q = move_gaussians(means, quats, A.detach(), q.detach())
                static = (m.hard_labels() == m.static)[:, None]
                moved_m = torch.where(static, moved_m, still_m)
                moved_q = torch.where(static, moved_q, still_q)
            means, quats = moved_m, moved_q
        feats = torch.cat([m.colors, m.weights], dim=-1)
        return rasterize(means, quats, m.scales, m.opacities, feats, view.viewmat, view.K, view.width, view.height,
                         median_depth=False)

    def _step(self, stage: str, state: str, view: TrainView | None = None, gaussians: bool = True) -> tuple[dict, object]:
        """One optimisation step on ``view`` (default: a random view of ``state``); with ``gaussians``
        off only the pose corrections move."""
        c, m = self.cfg, self.model
        views = self.views[state]
        view = view if view is not None else views[int(self.rng.integers(len(views)))]
        mode = "hard" if stage in ("hard", "poses") else "soft"
        pose = self._pose_of(state, view)
        out = self._render(view, state != self.canonical, mode, pose)
        rgb = out.features[..., :3]
        w = out.features[..., 3:]
        gt_rgb = view.rgb * view.mask[..., None]
        losses = rgbd_loss(rgb, out.depth, gt_rgb, view.depth, view.mask, c.lambda_ssim, c.lambda_depth, c.ssim_window)
        total = losses["rgbd"]
        if state != self.canonical and c.rgb_weight_other != 1.0:
            colour = (1 - c.lambda_ssim) * losses["l1"] + c.lambda_ssim * losses["dssim"]
            total = total - (1 - c.rgb_weight_other) * colour
        if c.lambda_sem > 0:
            losses["sem"] = part_cross_entropy(w, out.alpha, view.labels)
            total = total + c.lambda_sem * losses["sem"]
        if stage == "soft" and c.use_sparsity and c.lambda_sparsity > 0:
            knn = self._neighbours()
            sample = None
            if c.sparsity_samples and m.n > c.sparsity_samples:
                sample = torch.randint(0, m.n, (c.sparsity_samples,), generator=self.torch_gen)
            losses["sparsity"] = knn_sparsity(m.weights, knn, sample)
            total = total + c.lambda_sparsity * losses["sparsity"]
        if stage == "hard" and c.use_trajectory and c.lambda_traj > 0 and self._traj is not None:
            p, q, part = self._traj
            k = min(len(p), c.traj_samples)
            idx = torch.randint(0, len(p), (k,), generator=self.torch_gen)
            R, T = m.part_motion()
            losses["traj"] = trajectory_loss(R, T, part[idx], p[idx], q[idx])
            total = total + c.lambda_traj * losses["traj"]
        if pose is not None:
            losses["pose_prior"] = self._pose_prior(pose)
            total = total + c.lambda_pose_prior * losses["pose_prior"]
            self.pose_opt.zero_grad(set_to_none=True)
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        if gaussians:
            self.opt.step()
        if pose is not None:
            self.pose_opt.step()
            self._fix_gauge(state)
        losses["total"] = total.detach()
        losses["pairs"] = out.num_pairs
        return {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in losses.items()}, out

    def _neighbours(self) -> torch.Tensor:
        if self._knn is None or self.step_count % self.cfg.knn_every == 0 or len(self._knn) != self.model.n:
            pts = self.model.means.detach().cpu().numpy()
            k = min(self.cfg.knn_k + 1, len(pts))
            _, idx = cKDTree(pts).query(pts, k=k)
            self._knn = torch.as_tensor(idx[:, 1:], dtype=torch.long)
        return self._knn

    def _record(self, stage: str, i: int, losses: dict, t0: float) -> None:
        if i % 50 == 0:
            self.log.rows.append({"step": self.step_count, "stage": stage, "gaussians": self.model.n,
                                  "max_scale": round(float(self.model.scales.detach().max()), 5),
                                  "seconds": round(time.perf_counter() - t0, 2), **{k: round(v, 6) for k, v in losses.items()}})

    # ------------------------------------------------------------------ stages
    def warmup(self, progress: Progress | None = None, offset: int = 0, total: int = 0) -> None:
        c = self.cfg
        t0 = time.perf_counter()
        grad_acc = torch.zeros(self.model.n)
        grad_cnt = torch.zeros(self.model.n)
        for i in range(c.warmup_steps):
            losses, out = self._step("warmup", self.canonical)
            self.step_count += 1
            if c.densify_until > i >= 0:
                g = out.means2d.grad
                if g is not None:
                    view_w, view_h = self.views[self.canonical][0].width, self.views[self.canonical][0].height
                    gn = (g.detach() * torch.tensor([view_w / 2.0, view_h / 2.0])).norm(dim=-1)
                    vis = out.radii > 0
                    grad_acc[vis] += gn[vis]
                    grad_cnt[vis] += 1
            if c.densify_from <= i < c.densify_until and (i + 1) % c.densify_every == 0:
                self._densify(grad_acc / grad_cnt.clamp_min(1))
                grad_acc = torch.zeros(self.model.n)
                grad_cnt = torch.zeros(self.model.n)
            self._record("warmup", i, losses, t0)
            if progress:
                progress(offset + i + 1, total, "warm-up", losses["total"])
        self.log.seconds["warmup"] = time.perf_counter() - t0

    def soft(self, progress: Progress | None = None, offset: int = 0, total: int = 0) -> None:
        c = self.cfg
        t0 = time.perf_counter()
        lr0 = c.lr_position * self.extent
        lr1 = max(c.lr_position_min, 1e-12)
        for i in range(c.soft_steps):
            # Exponential decay of the position learning rate over the soft stage (supplementary eq. 17).
            self._set_position_lr(lr0 * (lr1 / lr0) ** (i / max(1, c.soft_steps - 1)))
            state = self.canonical if i % 2 == 0 else self.other
            losses, _ = self._step("soft", state)
            self.step_count += 1
            if i + 1 == c.prismatic_check_step:
                self._detect_prismatic()
            self._record("soft", i, losses, t0)
            if progress:
                progress(offset + i + 1, total, "soft", losses["total"])
        if c.soft_steps < c.prismatic_check_step:
            self._detect_prismatic()
        self.log.seconds["soft"] = time.perf_counter() - t0

    def hard(self, progress: Progress | None = None, offset: int = 0, total: int = 0) -> None:
        c = self.cfg
        t0 = time.perf_counter()
        self._set_position_lr(max(c.lr_position_min, 1e-12))
        self._traj = self._trajectory_targets()
        for i in range(c.hard_steps):
            state = self.canonical if i % 2 == 0 else self.other
            losses, _ = self._step("hard", state)
            self.step_count += 1
            self._record("hard", i, losses, t0)
            if progress:
                progress(offset + i + 1, total, "hard", losses["total"])
        self.log.seconds["hard"] = time.perf_counter() - t0

    def polish_poses(self, progress: Progress | None = None, offset: int = 0, total: int = 0) -> None:
        """The pose corrections alone against the finished Gaussians (hard motion): every training view
        of both states, ``pose_polish_passes`` times. Training visits each view a few dozen times only;
        with the model fixed, each view's pose then settles on what its images say."""
        c = self.cfg
        if self.pose_opt is None or c.pose_polish_passes <= 0:
            return
        t0 = time.perf_counter()
        i = 0
        for _ in range(c.pose_polish_passes):
            for state in (self.canonical, self.other):
                for k in self.rng.permutation(len(self.views[state])):
                    losses, _ = self._step("poses", state, self.views[state][int(k)], gaussians=False)
                    self._record("poses", i, losses, t0)
                    i += 1
                    if progress:
                        progress(offset + i, total, "camera poses", losses["total"])
        self.log.seconds["poses"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ pieces
    def _trajectory_targets(self):
        """Locality-filtered matches (canonical -> other) and the hard part of each start point."""
        if self.matches is None or len(self.matches) == 0 or not self.cfg.use_trajectory:
            return None
        pts = self.model.means.detach().cpu().numpy()
        _, nearest = cKDTree(pts).query(self.matches.p, k=1)
        part = self.model.hard_labels().detach().cpu().numpy()[nearest]
        t = lambda a, dt=torch.float32: torch.as_tensor(a, dtype=dt)
        self.log.events.append(f"hard stage: {len(self.matches)} filtered 3D correspondences in the trajectory loss")
        return t(self.matches.p), t(self.matches.q), t(part, torch.long)

    def _detect_prismatic(self) -> None:
        """A part whose rotation stays below the threshold is prismatic: rotation fixed to the identity."""
        m, c = self.model, self.cfg
        R, _ = m.part_motion()
        R = R.detach().cpu().numpy()
        with torch.no_grad():
            for j in range(m.n_parts):
                if j == m.static or bool(m.prismatic[j]):
                    continue
                angle = math.degrees(geodesic_angle(R[j], np.eye(3)))
                if angle >= c.prismatic_threshold_deg:
                    continue
                if c.prismatic_residual_guard and self.init_motions is not None:
                    pm = self.init_motions[j]
                    # A small rotation about a nearby pivot also has a small angle; whether a pure
                    # translation fits the part's points as well as the rigid motion tells them apart.
                    if not pm.translation_explains:
                        self.log.events.append(
                            f"part {j}: rotation {angle:.1f} deg < threshold but a translation fits its points worse "
                            f"(fitness {pm.translation_fitness:.2f} vs {pm.fitness:.2f}, RMSE "
                            f"{pm.translation_rmse * 1000:.1f} vs {pm.rmse * 1000:.1f} mm): revolute")
                        continue
                m.prismatic[j] = True
                pm = self.init_motions[j] if self.init_motions is not None else None
                keep = m.hard_labels() == j
                if pm is not None and pm.translation_T is not None and pm.translation_explains:
                    # The registration's best pure translation of the part's points.
                    m.motion_trans[j] = torch.as_tensor(pm.translation_T, dtype=torch.float32)
                elif keep.any():
                    # Keep the translation that moves the part's centroid where the soft motion did.
                    Rj, Tj = m.part_motion()
                    centroid = m.means[keep].mean(0)
                    target = Rj[j] @ centroid + Tj[j]
                    m.motion_trans[j] = target - centroid
                self.log.events.append(f"part {j}: rotation {angle:.1f} deg < {c.prismatic_threshold_deg:g} deg "
                                       f"after {c.prismatic_check_step} soft steps: prismatic")

    def _densify(self, grad: torch.Tensor) -> None:
        """3DGS adaptive density control: clone small, split large high-gradient Gaussians; prune transparent ones."""
        c, m = self.cfg, self.model
        with torch.no_grad():
            params = {k: getattr(m, k).detach() for k in m.GAUSSIAN_PARAMS}
            scales = torch.exp(params["log_scales"])
            big = scales.max(-1).values > c.densify_percent_dense * self.extent
            high = grad > c.densify_grad_threshold
            room = c.max_gaussians - m.n
            clone = high & ~big
            split = high & big
            if room <= 0:
                clone[:] = False
                split[:] = False
            elif int(clone.sum() + split.sum()) > room:
                order = torch.argsort(grad, descending=True)
                allowed = torch.zeros_like(high)
                allowed[order[:room]] = True
                clone &= allowed
                split &= allowed
            new = {k: [v] for k, v in params.items()}
            if clone.any():
                for k, v in params.items():
                    new[k].append(v[clone])
            if split.any():
                from recon.gaussians import quat_to_rotmat

                s = scales[split]
                R = quat_to_rotmat(params["quats"][split])
                for _ in range(2):
                    offset = torch.einsum("nij,nj->ni", R, torch.randn(s.shape, generator=self.torch_gen) * s)
                    for k, v in params.items():
                        val = v[split]
                        if k == "means":
                            val = val + offset
                        elif k == "log_scales":
                            val = val - math.log(1.6)
                        new[k].append(val)
            merged = {k: torch.cat(v) for k, v in new.items()}
            n_old = len(params["means"])
            drop = torch.zeros(len(merged["means"]), dtype=torch.bool)
            drop[:n_old] = split  # split parents are replaced by their children
            drop |= torch.sigmoid(merged["opacity_logits"]) < c.prune_opacity
            drop |= torch.exp(merged["log_scales"]).max(-1).values > 0.1 * self.extent
            keep = ~drop
            m.replace_gaussians({k: v[keep] for k, v in merged.items()})
        self._make_optimizer()
        self._knn = None
