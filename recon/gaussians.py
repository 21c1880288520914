"""Articulated 3D Gaussians (GaussianArt section 3): canonical Gaussians, N rigid motion bases, soft part weights.

Shapes: N Gaussians, P parts. Motion base ``j`` maps a canonical point to the other observed state:
``x' = R_j x + T_j``; the static part's base is the identity and is not a parameter.

Soft motion (eq. 3): ``R_i = sum_j w_ij R_j``, ``T_i = sum_j w_ij T_j``, ``mu'_i = R_i mu_i + T_i``.
The rasterizer takes a rotation and scales, not a covariance, so a Gaussian's *orientation* under
soft motion uses the normalised weighted quaternion of the bases (sign-aligned), a proper rotation;
its mean follows eq. 3 exactly. Hard motion (eq. 5): each Gaussian takes the motion of its argmax part.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """[..., 4] (w, x, y, z) -> [..., 3, 3]; q need not be unit."""
    q = F.normalize(q, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of [..., 4] (w, x, y, z) quaternions: the rotation ``a`` after ``b``."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


class ArticulatedGaussians(nn.Module):
    """Canonical Gaussians with part weights and per-part rigid motion to the other state.

    Parameters (all ``nn.Parameter``): ``means`` [N,3] m, ``quats`` [N,4], ``log_scales`` [N,3]
    (log m), ``opacity_logits`` [N], ``color_logits`` [N,3], ``weight_logits`` [N,P],
    ``motion_quats`` [P,4], ``motion_trans`` [P,3] m. ``static`` is the id of the part whose motion
    is the identity; ``prismatic`` [P] bool marks parts whose rotation is frozen to the identity.
    """

    def __init__(self, means: torch.Tensor, colors: torch.Tensor, weight_logits: torch.Tensor, scales: torch.Tensor,
                 opacity: float, static: int, motion_R: np.ndarray | None = None, motion_T: np.ndarray | None = None,
                 quats: torch.Tensor | None = None):
        super().__init__()
        n, p = weight_logits.shape
        dev = means.device
        self.n_parts = p
        self.static = int(static)
        self.means = nn.Parameter(means.clone())
        if quats is None:
            quats = torch.zeros(n, 4, device=dev)
            quats[:, 0] = 1
        self.quats = nn.Parameter(quats.clone())
        self.log_scales = nn.Parameter(torch.log(scales.clamp_min(1e-5)))
        self.opacity_logits = nn.Parameter(torch.full((n,), math.log(opacity / (1 - opacity)), device=dev))
        self.color_logits = nn.Parameter(torch.logit(colors.clamp(0.02, 0.98)))
        self.weight_logits = nn.Parameter(weight_logits.clone())
        mq = torch.zeros(p, 4, device=dev)
        mq[:, 0] = 1
        mt = torch.zeros(p, 3, device=dev)
        if motion_R is not None:
            for j in range(p):
                mq[j] = torch.as_tensor(rotmat_to_quat(motion_R[j]), dtype=torch.float32, device=dev)
                mt[j] = torch.as_tensor(motion_T[j], dtype=torch.float32, device=dev)
        self.motion_quats = nn.Parameter(mq)
        self.motion_trans = nn.Parameter(mt)
        self.register_buffer("prismatic", torch.zeros(p, dtype=torch.bool, device=dev))

    # ------------------------------------------------------------------ activations
    @property
    def n(self) -> int:
        return self.means.shape[0]

    @property
    def scales(self) -> torch.Tensor:
        return torch.exp(self.log_scales)

    @property
    def opacities(self) -> torch.Tensor:
        return torch.sigmoid(self.opacity_logits)

    @property
    def colors(self) -> torch.Tensor:
        return torch.sigmoid(self.color_logits)

    @property
    def weights(self) -> torch.Tensor:
        """[N, P] soft part weights (softmax of the logits)."""
        return torch.softmax(self.weight_logits, dim=-1)

    def hard_labels(self) -> torch.Tensor:
        return self.weight_logits.argmax(dim=-1)

    # ------------------------------------------------------------------ motion
    def part_quats(self) -> torch.Tensor:
        """[P, 4] unit quaternions of the bases: identity for the static part and prismatic parts."""
        q = F.normalize(self.motion_quats, dim=-1)
        ident = torch.tensor([1.0, 0, 0, 0], device=q.device).expand_as(q)
        frozen = self.prismatic.clone()
        frozen[self.static] = True
        return torch.where(frozen[:, None], ident, q)

    def part_trans(self) -> torch.Tensor:
        """[P, 3] translations; zero for the static part."""
        keep = torch.ones(self.n_parts, 1, device=self.motion_trans.device)
        keep[self.static] = 0
        return self.motion_trans * keep

    def part_motion(self) -> tuple[torch.Tensor, torch.Tensor]:
        """[P,3,3] rotations and [P,3] translations, canonical -> other state."""
        return quat_to_rotmat(self.part_quats()), self.part_trans()

    def posed(self, other_state: bool, mode: str = "soft") -> tuple[torch.Tensor, torch.Tensor]:
        """Means [N,3] and quaternions [N,4] in the canonical state or moved to the other state."""
        if not other_state:
            return self.means, self.quats
        R, T = self.part_motion()
        pq = self.part_quats()
        if mode == "hard":
            j = self.hard_labels()
            means = torch.einsum("nij,nj->ni", R[j], self.means) + T[j]
            return means, quat_multiply(pq[j], self.quats)
        w = self.weights
        Ri = torch.einsum("np,pij->nij", w, R)
        Ti = w @ T
        means = torch.einsum("nij,nj->ni", Ri, self.means) + Ti
        # Orientation: normalised blend of the bases' quaternions, each sign-aligned to the dominant one.
        dom = pq.detach()[w.argmax(-1)]  # only its sign is used (no gradient): no scatter back to pq
        sign = torch.sign((pq[None] * dom[:, None]).sum(-1)).clamp_min(0) * 2 - 1  # [N,P] +-1
        qi = F.normalize(torch.einsum("np,npk->nk", w * sign, pq[None].expand(len(w), -1, -1)), dim=-1)
        return means, quat_multiply(qi, self.quats)

    @torch.no_grad()
    def move_frame(self, H: np.ndarray) -> None:
        """Move the whole model by the rigid world transform ``H`` (4,4), in place: the Gaussians'
        means and orientations, and each part's motion conjugated (``R' = Rh R Rh^T``,
        ``T' = Rh T + th - R' th``), so the model is the same object in the moved frame."""
        dev = self.means.device
        Rh = torch.as_tensor(H[:3, :3], dtype=torch.float32, device=dev)
        th = torch.as_tensor(H[:3, 3], dtype=torch.float32, device=dev)
        qh = torch.as_tensor(rotmat_to_quat(H[:3, :3]), dtype=torch.float32, device=dev)
        qh_inv = qh * torch.tensor([1.0, -1, -1, -1], device=dev)
        Rn = Rh @ quat_to_rotmat(self.part_quats()) @ Rh.T  # as posed: the identity for static and prismatic parts
        self.means.copy_(self.means @ Rh.T + th)
        self.quats.copy_(quat_multiply(qh.expand_as(self.quats), self.quats))
        q = quat_multiply(quat_multiply(qh.expand_as(self.motion_quats), F.normalize(self.motion_quats, dim=-1)),
                          qh_inv.expand_as(self.motion_quats))
        self.motion_quats.copy_(q)
        self.motion_trans.copy_(self.motion_trans @ Rh.T + th - Rn @ th)

    # ------------------------------------------------------------------ densification
    GAUSSIAN_PARAMS = ("means", "quats", "log_scales", "opacity_logits", "color_logits", "weight_logits")

    def gaussian_params(self) -> list[nn.Parameter]:
        return [getattr(self, k) for k in self.GAUSSIAN_PARAMS]

    def replace_gaussians(self, new: dict[str, torch.Tensor]) -> None:
        for k in self.GAUSSIAN_PARAMS:
            setattr(self, k, nn.Parameter(new[k].detach().clone()))
