"""Every weight, count and threshold of the reconstruction, in one object, with two profiles.

``paper`` keeps the numbers of the GaussianArt paper (supplementary section 11) for a GPU at
800x800; ``cpu`` (the default) scales the schedule to a 2-core CPU at ~128 px. Lengths are metres,
angles degrees where the field name says so.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Literal


@dataclass
class ReconConfig:
    profile: str = "cpu"
    # ------------------------------------------------------------------ data
    max_resolution: int = 128  # images larger than this are downscaled (keeps the aspect ratio)
    views_per_step: int = 1  # training views rendered per optimisation step
    # ------------------------------------------------------------------ initialisation
    init_points: int = 6000  # Gaussians initialised from canonical-state RGB-D (paper: 5,000)
    init_logit: float = 4.0  # one-hot part affinity w' before the softmax (paper eq. 7 uses 1)
    init_opacity: float = 0.5
    canonical: Literal["auto", "start", "end"] = "auto"  # "auto": the state with better visibility
    motion_init: bool = True  # register each part's points between the states before training
    refine_motion: bool = True  # after training, register each part's depth between the states from the learned motion
    # Of a part's depth, only the surface both states saw is registered (a face seen in one state alone
    # is pulled onto whatever lies nearest in the other and biases the motion), and forwards and
    # backwards (each state's points onto the other's surface), averaged: recon/refine.py.
    refine_covisible: bool = True
    refine_covisible_min: float = 0.5  # under a start leaving less than this share covisible, every point is registered first
    refine_symmetric: bool = True
    # The fine registration pass is repeated, its covisible points chosen again each time, until a
    # pass moves no point of the part by refine_settle (m), at most refine_rounds passes: each pass
    # keeps the points its start aligns, so along what the depth barely pins (a door slid in its own
    # plane: the hinge line off along the door's normal) one pass goes only part of the way.
    refine_rounds: int = 8
    refine_settle: float = 0.0001
    # A turning part's registered motion is then moved, within what the depth leaves open, onto a
    # motion a hinge makes (a turn with no slide along its axis): a round door's turn about its own
    # centre, a slab's spin in its own plane cost ICP almost nothing, and leave the axis tilted.
    refine_hinge: bool = True
    # A joint axis within axis_snap_deg of a direction of the static body's square frame (its flat
    # faces' normals, recon/body_frame.py) is then moved onto that direction, in the registration's
    # cost: a drawer slides along its cabinet's sides, a door turns about one of its body's edges,
    # and the body's faces know their directions better than a short slide knows its own.
    axis_snap_deg: float = 2.0  # 0: never
    axis_snap_slide_reach: float = 0.003  # m: a slide is also snapped within this sideways over its travel
    axis_face_share: float = 0.03  # a face holds at least this share of the body's thinned depth points
    axis_max_faces: int = 8
    axis_square_deg: float = 10.0  # a face within this of a frame direction counts towards it ...
    axis_face_agree_deg: float = 1.0  # ... unless, with the frame fitted, it lies further than this off it
    axis_outline_fill: float = 0.9  # where all faces share one normal, the outlines whose hull fills this share of a rectangle, if two agree, give the others
    axis_ransac_tries: int = 300
    # When motions fit a part's geometry alike (a symmetric slab's turn and its mirror), what decides:
    # recon.motion_init.TieBreak (matches, free space along the path, the hinge's attachment, colours).
    tie_mirrors: bool = True  # also try each part's mirror motions (half turns about its principal axes)
    tie_cost: float = 0.02  # two fits tie when their truncated least-squares costs differ by this ...
    tie_cost_relative: float = 0.25  # ... plus this fraction of the better one's
    tie_match_gate: float = 0.01  # x extent (at least 1 cm): a match agrees with a motion within this
    tie_match_margin: int = 3  # a motion agreeing with this many fewer matches (and at most half) is dropped
    tie_evidence_band: float = 0.2  # matches, free space and attachment choose among fits within this cost of the best
    tie_sweep_steps: int = 5  # poses sampled along a motion's path between the states
    tie_sweep_margin: float = 0.15  # a path with this larger a fraction never seen empty than the best's is dropped
    tie_attach_margin: float = 0.1  # x swing radius: a turn's line further off the object than the nearest-passing one's by this is dropped
    tie_min_turn_deg: float = 10.0  # a smaller turn has no line to place
    # Depth pixels that agree with none of their inner neighbours to this x their depth are mixed
    # pixels at depth edges and are dropped before anything reads the depth (recon.data.flying_pixels); 0: keep all.
    flying_rel: float = 0.02
    # Depth noise (std) up to this x a pixel's footprint on the surface is kept as it is; noisier depth
    # (far objects, noise growing with depth squared) is smoothed until it is, before anything reads it
    # (recon.data.denoised_depth): its normals would be scrambled (registration, ICP, creases). The
    # bilateral filter keeps steps larger than denoise_edge x the noise (at 3-4 x a step is no noise).
    # denoise_ratio 0: never smoothed.
    denoise_ratio: float = 0.2
    denoise_edge: float = 4.0

    # ------------------------------------------------------------------ two recordings (recon/recordings.py)
    # A capture whose states come from two recordings in unrelated frames (capture.json state_frames
    # "separate", `twin reconstruct --unregistered`) has its end recording registered to the start one.
    recordings_voxel: float = 0.02  # x object extent: voxel of the global (FPFH + RANSAC) stage
    recordings_fine_voxel: float = 0.004  # x object extent: voxel of the final ICP
    recordings_inlier: float = 0.01  # x object extent: a point this close to the other recording's surface overlaps it
    recordings_noise_gate: float = 3.0  # ... or this x the surfaces' thickness std, where noise makes them thicker
    recordings_hypotheses: int = 4  # seeded RANSAC runs (the identity is always tried too)
    recordings_drift: float = 0.01  # an ICP step that drops the agreeing overlap this far below its best is not taken
    recordings_half_turns: bool = True  # also try the best hypothesis half a turn about each principal axis
    recordings_colour_tol: float = 0.05  # a pair agrees where its colours differ by less than this (0-1) in every channel
    recordings_min_overlap: float = 0.45  # below this share of the end surface on the start's, the registration is refused
    recordings_min_points: int = 500  # fewer smooth depth points per recording: refused (on one part: the whole object)

    # ------------------------------------------------------------------ camera poses (recon/poses.py)
    # The poses are refined only when the capture states them uncertain (pose_sigma_deg / _mm > 0,
    # `twin reconstruct --pose-noise-deg/--pose-noise-mm`): refining exact poses only adds error.
    # Three steps, each only when the poses are stated uncertain: (1) each state's views registered to
    # each other on their depth and shading, all views solved together, before anything lifts pixels
    # to 3D (mask consistency, discovery, motion initialisation, training see the corrected poses);
    # (2) per-view corrections learned with the Gaussians, off by default (after (1) it turned the
    # views' rotations back towards their error); (3) after training, as the first step of the final
    # motion refinement (refine_motion), the other state's views moved by one shared correction onto
    # the canonical state's static part, so both states share one frame, errors and all, and the
    # motions are measured within it. docs/robustness.md has the side-by-side runs.
    register_views: bool = True  # (1), recon/poses.py
    register_between_states: bool = False  # then the end state's depth to the start state's (two recordings in two frames)
    register_rounds: int = 20  # Gauss-Newton rounds, all views together (stops early when no view moves)
    register_converged_deg: float = 0.002  # a round in which no view turns more than this ends the registration
    register_points: int = 3000  # depth points per view
    register_neighbours: int = 8  # each view is registered to this many views seen from the nearest directions
    register_jointly: bool = True  # each round solves all views' increments together (False: each view alone)
    register_max_dist: float = 0.01  # x object extent: final pairing gate (the first rounds allow 4x this, or 3 stated stds)
    register_min_cos: float = 0.7  # paired points' normals agree at least this much
    register_flat_cos: float = 0.95  # a pixel is registered only where its normal agrees with its neighbours' (no creases)
    # The views' shading (log luminance) joins their depth: it pins the slide along the line where a
    # view's faces meet, which depth leaves open. Weight against the depth pairs; 0: depth only.
    register_photometric: float = 1.0
    register_blur_px: float = 1.0  # Gaussian blur (pixels) of the shading before its gradient is read
    # Each depth pair counts as this many independent observations against the prior: neighbouring
    # pixels share their errors (quantisation steps, smoothed normals), so the pairs are far from independent.
    register_data_weight: float = 0.03
    pose_sigma_deg: float = 0.0  # how far the given camera poses are believed off (std): the prior towards them
    pose_sigma_mm: float = 0.0
    # The frame a state's registered views keep (depth cannot see all views moved together): "mean",
    # the given poses' mean, the best estimate when their errors are independent; "first", the first
    # view's (in the capture's order), as odometry's frame is its first view's and its error grows
    # along the recording; "auto", "first" where the corrections drift along the views' order, i.e.
    # their von Neumann ratio (about 1 for independent errors) lies register_drift_z of its stds below 1.
    register_frame: str = "auto"
    register_drift_z: float = 3.0
    register_max_deg: float = 5.0  # a view's correction beyond this is refused (kept as given)
    register_max_mm: float = 100.0  # ... or one moving the object's centre further than this
    register_other_state: bool = True  # (3), recon/refine.py
    register_onto_common: bool = True  # (3) first moves the other state's views together, by one correction
    # (3) then both states' views and the model move into the frame of both states' given poses (by
    # the other state's share of the correction): every view's given pose counts, not only the
    # canonical state's; of two recordings in unrelated frames, the start one's frame.
    register_both_frames: bool = True
    register_onto_views: bool = False  # (3) then registers each view alone (after the joint registration within the states it undid their consistency)
    refine_poses: bool = False  # (2), recon/camera_pose.py
    pose_refine_from: int = 100  # warm-up steps before the poses move (the Gaussians need a surface first)
    lr_pose_rotation: float = 5e-4  # rad per Adam step
    lr_pose_translation: float = 5e-4  # x scene extent per Adam step
    pose_polish_passes: int = 2  # after training, passes over every view moving its pose alone
    lambda_pose_prior: float = 0.01  # weight of the prior towards the given poses (stds pose_sigma_deg / _mm)
    # ------------------------------------------------------------------ schedule (iterations)
    warmup_steps: int = 400
    soft_steps: int = 500
    hard_steps: int = 300
    prismatic_check_step: int = 200  # soft steps after which a part rotating < threshold is prismatic
    prismatic_threshold_deg: float = 15.0
    prismatic_residual_guard: bool = True  # also require a pure translation to explain the part's motion
    # ------------------------------------------------------------------ densification (warm-up only)
    densify_from: int = 150
    densify_until: int = 400
    densify_every: int = 100
    densify_grad_threshold: float = 0.0002  # view-space positional gradient (NDC units, as 3DGS)
    densify_percent_dense: float = 0.01  # x scene extent: clone below, split above
    prune_opacity: float = 0.01
    max_gaussians: int = 10000
    # ------------------------------------------------------------------ learning rates
    lr_position: float = 1.6e-4  # x scene extent (3DGS convention), decayed to lr_position_final
    lr_position_final: float = 1.6e-6
    lr_position_min: float = 1e-8  # paper: min_lr 1e-8 at the end of the soft stage
    lr_scale: float = 5e-3
    lr_rotation: float = 1e-3
    lr_opacity: float = 5e-2
    lr_color: float = 2.5e-3
    lr_weights: float = 5e-2
    lr_motion_rotation: float = 3e-3
    lr_motion_translation: float = 1e-3  # x scene extent
    # ------------------------------------------------------------------ losses
    lambda_ssim: float = 0.2
    lambda_depth: float = 0.5
    lambda_sem: float = 0.5
    lambda_sparsity: float = 1.0
    lambda_traj: float = 1.0
    rgb_weight_other: float = 1.0  # weight of the colour terms on the non-canonical state (experiments)
    knn_k: int = 8  # neighbours in the sparsity term
    knn_every: int = 100  # steps between neighbour-list updates
    sparsity_samples: int = 4096  # Gaussians per step the sparsity term is evaluated on (all: 0)
    ssim_window: int = 11
    # ------------------------------------------------------------------ correspondences (hard stage)
    traj_neighbour_views: int = 3  # state-1 views matched against each state-0 view
    traj_radius: float = 0.01  # r: 3D locality filter neighbourhood (m)
    traj_radius_out: float = 0.02  # r': a match is kept if its end point is within r' of its neighbours' mean
    traj_samples: int = 2048  # correspondences per step
    sift_features: int = 2000
    sift_ratio: float = 0.75
    # ------------------------------------------------------------------ ablations
    use_sparsity: bool = True
    use_trajectory: bool = True
    use_part_init: bool = True  # initialise part weights from the masks (else uniform)
    # ------------------------------------------------------------------ mesh extraction
    # A small part touching a moving part, left in place by its own motion once the moving part's is
    # taken out (a knob on a door), is hung below that part (recon/carriers.py): 0 size ratio: never.
    carry_size_ratio: float = 0.3  # its extent at most this share of its carrier's
    carry_contact: float = 0.015  # m: within this of the carrier's surface
    carry_in_place: float = 0.25  # relative to the carrier its centroid moves less than this share of its
    # extent and of the carrier's displacement of it
    carry_face_cone_deg: float = 10.0  # the carrier's face it turns square to: its triangles this near the normal beside it
    mesh_voxel: float = 0.004  # grid of the part surfaces' signed field (m)
    mesh_shell: float = 0.006  # the part meshes lie this far outside the observed surface (m)
    mesh_min_component: float = 0.1  # drop connected components below this fraction of the largest
    mesh_source: str = "capture"  # part surfaces from the captured depth, or "gaussians" (rendered depth)
    mesh_label_support: float = 0.015  # discovered labels: keep pixels with a Gaussian of their part this near (m)
    mesh_upsample: int = 4  # besides its measured pixels, each depth map is filled this many times finer inside smooth patches
    mesh_views_other_state: bool = True  # also fuse part depth rendered at the other state's cameras
    mesh_max_faces: int = 40000  # per part, after quadric decimation (simulators choke on 200k-face meshes)
    # Before that decimation a large shell loses the triangles that move its surface by less than this (m):
    # mostly those tiling its flat walls (twin.meshes.collapse_flat); 0: off.
    mesh_flat_tolerance: float = 0.0005
    # A part whose surface fills more cells of mesh_voxel / 2 than this gets a coarser grid (so many cells):
    # its shell and the decimation to mesh_max_faces stay bounded on large objects (recon.mesh.part_voxel); 0: off.
    mesh_max_cells: int = 100000
    mesh_visual: bool = True  # also write each part's observed surface (the shell moved mesh_shell inward) as its visual mesh
    # ------------------------------------------------------------------ joint limits
    limit_margin_deg: float = 5.0
    limit_margin_m: float = 0.01

    @classmethod
    def cpu(cls, **kw) -> "ReconConfig":
        return cls(**kw)

    @classmethod
    def paper(cls, **kw) -> "ReconConfig":
        """The paper's numbers (GPU, 800x800, 100 views per state)."""
        base = dict(profile="paper", max_resolution=800, init_points=5000, init_logit=1.0, warmup_steps=6000,
                    soft_steps=4000, hard_steps=4000, prismatic_check_step=1000, prismatic_residual_guard=False,
                    densify_from=500, densify_until=6000, max_gaussians=300000, lr_position_final=1e-8,
                    sparsity_samples=0)
        base.update(kw)
        return cls(**base)

    @classmethod
    def tiny(cls, **kw) -> "ReconConfig":
        """A seconds-long schedule for tests: still a real reconstruction, just a short one."""
        base = dict(profile="tiny", max_resolution=64, init_points=2500, warmup_steps=150, soft_steps=250,
                    hard_steps=120, prismatic_check_step=80, densify_from=50, densify_until=120,
                    densify_every=50, max_gaussians=5000, knn_every=50, traj_samples=512)
        base.update(kw)
        return cls(**base)

    @classmethod
    def named(cls, profile: str, **kw) -> "ReconConfig":
        makers = {"cpu": cls.cpu, "paper": cls.paper, "tiny": cls.tiny}
        if profile not in makers:
            raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(makers)}")
        return makers[profile](**kw)

    @property
    def poses_uncertain(self) -> bool:
        """The capture's camera poses are stated to carry error."""
        return self.pose_sigma_deg > 0 or self.pose_sigma_mm > 0

    @property
    def registers_views(self) -> bool:
        """The depth registration of the views runs (asked for, and the poses stated uncertain)."""
        return self.register_views and self.poses_uncertain

    @property
    def refines_poses(self) -> bool:
        """Per-view pose corrections are learned with the Gaussians (asked for, and the poses stated uncertain)."""
        return self.refine_poses and self.poses_uncertain

    def pose_sigmas(self) -> tuple[float, float]:
        """The stated pose stds (rad, m), each at least 0.01 deg / 0.1 mm (a zero one is a stiff prior, not a division by zero)."""
        return math.radians(max(self.pose_sigma_deg, 0.01)), max(self.pose_sigma_mm, 0.1) / 1000

    def with_(self, **kw) -> "ReconConfig":
        return replace(self, **kw)

    def tie_break(self):
        """The :class:`recon.motion_init.TieBreak` of these fields."""
        from recon.motion_init import TieBreak

        return TieBreak(self.tie_mirrors, self.tie_cost, self.tie_cost_relative, self.tie_match_gate,
                        self.tie_match_margin, self.tie_evidence_band, self.tie_sweep_steps, self.tie_sweep_margin,
                        self.tie_attach_margin, self.tie_min_turn_deg)

    def axis_snap(self):
        """The :class:`recon.body_frame.AxisSnap` of these fields."""
        from recon.body_frame import AxisSnap

        return AxisSnap(snap_deg=self.axis_snap_deg, slide_reach=self.axis_snap_slide_reach,
                        face_share=self.axis_face_share, max_faces=self.axis_max_faces, square_deg=self.axis_square_deg,
                        agree_deg=self.axis_face_agree_deg, outline_fill=self.axis_outline_fill,
                        tries=self.axis_ransac_tries)

    def carry_rule(self):
        """The :class:`recon.carriers.CarryRule` of these fields."""
        from recon.carriers import CarryRule

        return CarryRule(size_ratio=self.carry_size_ratio, contact=self.carry_contact, in_place=self.carry_in_place,
                         face_cone_deg=self.carry_face_cone_deg)

    def to_json(self) -> dict:
        return asdict(self)

