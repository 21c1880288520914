"""Evaluate a predicted twin against a capture's peer-format ground truth (``gt/``), as the peers do.

:func:`evaluate` reads only the files every peer data set ships (``gt/trans.json`` and the per-state
``gt/{state}/*_rotate.ply`` meshes; never ``gt/twin/``), matches predicted movable parts to the true
ones, and returns the metrics of :mod:`recon.metrics` as a JSON-serialisable dict.

Decisions where the peer description leaves room (see also :mod:`recon.metrics`):

* A predicted *part* is a rigid group: a part reached through a movable joint (or the root) plus
  every part hanging below it through fixed joints only. The static part is the root's group.
* The predicted motion of a movable part is its joint's own: ``pose_end @ inv(pose_start)`` of the
  joint's child with its parent's motion taken out (:func:`joint_own_motion`; for a joint on the
  body, the child's world motion); its axis comes from that motion (:func:`recon.metrics.joint_from_motion`) using the predicted
  joint's type. If the motion does not determine an axis (the two states are equal), the predicted
  joint's declared axis and origin, placed by its parent's start pose, are used instead.
* The true axis is ``trans.json``'s ``(o, d)`` (for a nested joint, `twin synth` writes the joint's
  own axis placed by its parent's start pose, :func:`twin.synth.synthesize.trans_info`); the true
  motion is rebuilt from it (rotation about
  the line by ``r - l`` degrees, or translation along the normalised ``d`` by ``r - l``).
* Part Motion uses the *true* joint's type (degrees or metres). Axis Pos is 0 for a prismatic true
  joint and ``null`` for a revolute true joint matched to a prismatic prediction (a prismatic motion
  has no line); means skip ``null`` values, and ``types_correct`` is false in that case.
* The 10%-component filter runs on every predicted part mesh on its own (surface area; see
  :func:`recon.metrics.filter_small_components`) before parts are posed and concatenated into the
  static and the whole-object meshes; ground-truth meshes are used as they are. Filtering the whole
  object at once would delete small true parts (a door of 5% of the body's area).
* Matching: cost(pred k, true i) = CD-m of the state where it is smaller (on the first
  :data:`MATCH_SAMPLES` of each mesh's samples, for speed) + Axis Ang + Axis Pos (as reported) plus
  :data:`TYPE_MISMATCH_COST` if the joint types differ, so types agree wherever the counts allow.
  All assignments are tried when both counts are <= 6, else the Hungarian algorithm.
"""

from __future__ import annotations

import json
import math
from itertools import permutations
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from recon.metrics import (
    AXIS_POS_SCALE,
    CD_SCALE,
    MIN_COMPONENT_FRACTION,
    PRISMATIC,
    REVOLUTE,
    axis_angle_error,
    axis_position_error,
    chamfer_points,
    filter_small_components,
    joint_from_motion,
    joint_kind,
    part_motion_error,
    sample_surface,
)
from twin.errors import InputError
from twin.geometry import invert, joint_motion
from twin.model import Twin

STATES = ("start", "end")
TYPE_MISMATCH_COST = 1e6
MAX_PERMUTATION = 6
MATCH_SAMPLES = 1000  # surface points per mesh in the matching cost (reported CDs use all n_samples)


# ------------------------------------------------------------------------------------ ground truth
def gt_root(gt_dir: str | Path) -> Path:
    """The ``gt/`` folder of a capture folder (``gt_dir`` itself if it already holds trans.json)."""
    gt_dir = Path(gt_dir)
    if (gt_dir / "gt" / "trans.json").is_file():
        return gt_dir / "gt"
    if (gt_dir / "trans.json").is_file():
        return gt_dir
    raise InputError(gt_dir / "gt" / "trans.json", "missing: expected the capture's ground truth (gt/trans.json)")


def load_trans_info(path: str | Path) -> list[dict[str, Any]]:
    """The ``trans_info`` entries of a peer ``trans.json`` as a list, validated and normalised.

    Each entry becomes ``{"type": "revolute"|"prismatic", "o": (3,), "d": (3,) unit, "amount":
    r - l (radians or scene units), "motion": (4,4) start-to-end}``.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "missing: expected the ground-truth joints (trans.json)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid JSON: {exc}") from None
    if not isinstance(data, dict) or "trans_info" not in data:
        raise InputError(path, "missing", "trans_info")
    info = data["trans_info"]
    if isinstance(info, dict):
        info = [info]
    if not isinstance(info, list):
        raise InputError(path, "expected a list of joints (or one joint object)", "trans_info")
    out = []
    for i, e in enumerate(info):
        f = f"trans_info[{i}]"
        try:
            kind = joint_kind(e["type"])
        except (KeyError, TypeError):
            raise InputError(path, "missing", f + ".type") from None
        except ValueError:
            raise InputError(path, f"got {e['type']!r}; expected 'rotate' or 'translate'", f + ".type") from None
        try:
            axis = e["axis"]
            d = np.asarray(axis["d"], dtype=np.float64).reshape(3)
            o = np.asarray(axis.get("o", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3)
        except (KeyError, TypeError, ValueError):
            raise InputError(path, "expected {'o': [x, y, z], 'd': [x, y, z]}", f + ".axis") from None
        n = float(np.linalg.norm(d))
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(o)) and n > 1e-12):
            raise InputError(path, "expected a finite point o and a non-zero direction d", f + ".axis")
        d = d / n
        key = "rotate" if kind == REVOLUTE else "translate"
        try:
            amount = float(e[key]["r"]) - float(e[key]["l"])
        except (KeyError, TypeError, ValueError):
            raise InputError(path, "expected {'l': start, 'r': end} numbers", f"{f}.{key}") from None
        if kind == REVOLUTE:
            amount = math.radians(amount)
        out.append({"type": kind, "o": o, "d": d, "amount": amount, "motion": joint_motion(kind, o, d, amount)})
    return out


def _load_mesh(path: Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise InputError(path, "missing: expected a ground-truth mesh (peer layout gt/{state}/...)")
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise InputError(path, f"cannot read mesh: {exc}") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InputError(path, "mesh has no triangles")
    return m


# ------------------------------------------------------------------------------------ prediction
def rigid_groups(twin: Twin) -> dict[str, list[str]]:
    """Part names of each rigid group, keyed by its head: the root or the child of a movable joint."""
    heads: dict[str, str] = {}

    def head(name: str) -> str:
        if name not in heads:
            j = twin.parent_joint(name)
            heads[name] = name if j is None or j.type != "fixed" else head(j.parent)
        return heads[name]

    groups: dict[str, list[str]] = {}
    for p in twin.parts:
        groups.setdefault(head(p.name), []).append(p.name)
    return groups


def joint_own_motion(poses: dict[str, dict[str, np.ndarray]], parent: str, child: str) -> np.ndarray:
    """(4,4) start-to-end motion of ``child`` relative to ``parent``, in the world at the start state:
    the child's world motion with its parent's taken out (``poses[state][part]``: world poses). For a
    part on the body it is its world motion; for a knob on a door, the knob's own turn."""
    parent_motion = poses["end"][parent] @ invert(poses["start"][parent])
    return invert(parent_motion) @ poses["end"][child] @ invert(poses["start"][child])


def _predicted_axis(twin: Twin, joint, motion: np.ndarray, start_poses: dict[str, np.ndarray]):
    kind = joint_kind(joint.type)
    try:
        d, o, _ = joint_from_motion(motion, kind=kind)
        return d, o
    except ValueError:  # no motion between the states: the declared axis, placed at the start state
        P = start_poses[joint.parent]
        d = P[:3, :3] @ np.asarray(joint.axis, dtype=np.float64)
        d = d / np.linalg.norm(d)
        o = P[:3, :3] @ np.asarray(joint.origin, dtype=np.float64) + P[:3, 3]
        if kind == PRISMATIC:
            return d, np.zeros(3)
        return d, o - (o @ d) * d


# ------------------------------------------------------------------------------------ matching
def match_parts(cost: np.ndarray, max_permutation: int = MAX_PERMUTATION) -> list[tuple[int, int]]:
    """Minimum-total-cost one-to-one assignment of rows (predicted) to columns (true), as (row, col)
    pairs sorted by column; ``min(rows, cols)`` pairs. Exhaustive over permutations when both counts
    are <= ``max_permutation`` (ties: the first in lexicographic order), else Hungarian."""
    cost = np.asarray(cost, dtype=np.float64)
    n_p, n_g = cost.shape
    if n_p == 0 or n_g == 0:
        return []
    if max(n_p, n_g) <= max_permutation:
        best, best_pairs = math.inf, []
        if n_p >= n_g:
            cols = np.arange(n_g)
            for perm in permutations(range(n_p), n_g):
                total = float(cost[list(perm), cols].sum())
                if total < best:
                    best, best_pairs = total, list(zip(perm, cols.tolist()))
        else:
            rows = np.arange(n_p)
            for perm in permutations(range(n_g), n_p):
                total = float(cost[rows, list(perm)].sum())
                if total < best:
                    best, best_pairs = total, list(zip(rows.tolist(), perm))
        pairs = best_pairs
    else:
        r, c = linear_sum_assignment(cost)
        pairs = list(zip(r.tolist(), c.tolist()))
    return sorted(((int(a), int(b)) for a, b in pairs), key=lambda rc: rc[1])


# ------------------------------------------------------------------------------------ evaluate
class _Sampled:
    """Surface samples of one mesh and their KD-trees (all of them, and the first ``MATCH_SAMPLES``)."""

    def __init__(self, mesh: trimesh.Trimesh, n: int, seed: int):
        self.points = sample_surface(mesh, n, seed)
        self.tree = cKDTree(self.points)
        self.coarse = self.points[:MATCH_SAMPLES]  # a prefix of i.i.d. uniform samples is uniform
        self.coarse_tree = cKDTree(self.coarse) if len(self.coarse) < len(self.points) else self.tree


def _cd(a: _Sampled, b: _Sampled, coarse: bool = False) -> float:
    if coarse:
        return CD_SCALE * chamfer_points(a.coarse, b.coarse, a.coarse_tree, b.coarse_tree)
    return CD_SCALE * chamfer_points(a.points, b.points, a.tree, b.tree)


def _posed(meshes: dict[str, trimesh.Trimesh], names: list[str], poses: dict[str, np.ndarray]) -> trimesh.Trimesh:
    out = []
    for n in names:
        m = meshes[n].copy()
        m.apply_transform(poses[n])
        out.append(m)
    return out[0] if len(out) == 1 else trimesh.util.concatenate(out)


def _f(x: float | None) -> float | None:
    return None if x is None else float(x)


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _pair_metrics(movable, pred_axis, pred_motion, gt_joints, pr_s, gt_s):
    """Every (predicted k, true i) pair's metrics and the matching cost [K, I] (coarse CD-m in the state
    where it is smaller + axis errors + a type-mismatch penalty), from the predicted axes/motions and
    both sides' surface samples."""
    n_gt = len(gt_joints)
    pair: dict[tuple[int, int], dict[str, Any]] = {}
    cost = np.zeros((len(movable), n_gt))
    for k, j in enumerate(movable):
        p_kind = joint_kind(j.type)
        d_p, o_p = pred_axis[k]
        for i, g in enumerate(gt_joints):
            ang = axis_angle_error(d_p, g["d"])
            if g["type"] == PRISMATIC:
                pos = 0.0
            elif p_kind == REVOLUTE:
                pos = axis_position_error(o_p, d_p, g["o"], g["d"])
            else:
                pos = None
            motion = part_motion_error(pred_motion[k], g["motion"], g["type"])
            # A part is identified by the state its shape fits best: a wrong motion moves only the
            # other state's copy away, and there a small part lies nearer a large wrong part's surface
            # than its own (a mean over the states let such a part take the large one's match).
            cd_coarse = min(_cd(pr_s[s]["dynamic"][k], gt_s[s]["dynamic"][i], coarse=True) for s in STATES)
            pair[k, i] = {"axis_ang": ang, "axis_pos": pos, "part_motion": motion,
                          "type_correct": p_kind == g["type"]}
            cost[k, i] = cd_coarse + ang + (pos or 0.0) + (0.0 if p_kind == g["type"] else TYPE_MISMATCH_COST)
    return pair, cost


def _joint_entries(gt_joints, by_gt: dict[int, int], pair, movable) -> list[dict[str, Any]]:
    """One report entry per true movable part (in ``trans.json`` order), with its matched prediction's metrics."""
    joints = []
    for i, g in enumerate(gt_joints):
        entry: dict[str, Any] = {"gt_index": i, "gt_type": g["type"],
                                 "part_motion_unit": "deg" if g["type"] == REVOLUTE else "m"}
        if i in by_gt:
            k = by_gt[i]
            m = pair[k, i]
            entry.update({"pred_part": movable[k].child, "pred_joint": movable[k].name,
                          "pred_type": joint_kind(movable[k].type), "type_correct": bool(m["type_correct"]),
                          "axis_ang": _f(m["axis_ang"]), "axis_pos": _f(m["axis_pos"]),
                          "part_motion": _f(m["part_motion"]), "cd_m": _f(m["cd_m"])})
        else:
            entry.update({"pred_part": None, "pred_joint": None, "pred_type": None, "type_correct": None,
                          "axis_ang": None, "axis_pos": None, "part_motion": None, "cd_m": None})
        joints.append(entry)
    return joints


def evaluate(pred: Twin, gt_dir: str | Path, n_samples: int = 10000, seed: int = 0, *,
             filter_components: bool = True) -> dict[str, Any]:
    """Metrics of ``pred`` against the peer-format ground truth of the capture folder ``gt_dir``.

    Args:
        pred: the predicted twin (its ``start``/``end`` states must be the captured ones).
        gt_dir: the capture folder (holding ``gt/``), or the ``gt/`` folder itself.
        n_samples: surface points per mesh for every Chamfer distance.
        seed: seed of every mesh's surface sampling.
        filter_components: drop predicted components under 10% of their part's largest (the peers do).
    Returns:
        A JSON-serialisable dict (see the module doc and :func:`format_table`): ``joints`` (one entry
        per true movable part, in ``trans.json`` order), ``mean``, ``cd_s``, ``cd_w``,
        ``part_count``, ``missing_gt_parts``, ``extra_pred_parts``, ``types_correct``, ``settings``.
    """
    root = gt_root(gt_dir)
    gt_joints = load_trans_info(root / "trans.json")
    n_gt = len(gt_joints)
    gt_mesh = {s: {"static": _load_mesh(root / s / f"{s}_static_rotate.ply"),
                   "whole": _load_mesh(root / s / f"{s}_rotate.ply"),
                   "dynamic": [_load_mesh(root / s / f"{s}_dynamic_{i}_rotate.ply") for i in range(n_gt)]}
               for s in STATES}

    # Prediction: rigid groups, per-part cleaned meshes, start-to-end motions and axes.
    groups = rigid_groups(pred)
    movable = list(pred.movable_joints)
    clean = {p.name: (filter_small_components(pred.mesh(p), MIN_COMPONENT_FRACTION) if filter_components
                      else pred.mesh(p)) for p in pred.parts}
    poses = {s: pred.part_poses(pred.state_config(s)) for s in STATES}
    pred_motion, pred_axis = [], []
    for j in movable:
        M = joint_own_motion(poses, j.parent, j.child)
        pred_motion.append(M)
        pred_axis.append(_predicted_axis(pred, j, M, poses["start"]))

    # Surface samples, once per mesh and state.
    gt_s = {s: {"static": _Sampled(gt_mesh[s]["static"], n_samples, seed),
                "whole": _Sampled(gt_mesh[s]["whole"], n_samples, seed),
                "dynamic": [_Sampled(m, n_samples, seed) for m in gt_mesh[s]["dynamic"]]} for s in STATES}
    pr_s = {s: {"static": _Sampled(_posed(clean, groups[pred.root.name], poses[s]), n_samples, seed),
                "whole": _Sampled(_posed(clean, [p.name for p in pred.parts], poses[s]), n_samples, seed),
                "dynamic": [_Sampled(_posed(clean, groups[j.child], poses[s]), n_samples, seed) for j in movable]}
            for s in STATES}

    pair, cost = _pair_metrics(movable, pred_axis, pred_motion, gt_joints, pr_s, gt_s)
    matches = match_parts(cost)
    by_gt = {i: k for k, i in matches}
    for k, i in matches:  # the reported CD-m: all samples
        pair[k, i]["cd_m"] = float(np.mean([_cd(pr_s[s]["dynamic"][k], gt_s[s]["dynamic"][i]) for s in STATES]))

    joints = _joint_entries(gt_joints, by_gt, pair, movable)

    cd_s = float(np.mean([_cd(pr_s[s]["static"], gt_s[s]["static"]) for s in STATES]))
    cd_w = float(np.mean([_cd(pr_s[s]["whole"], gt_s[s]["whole"]) for s in STATES]))
    matched = [e for e in joints if e["pred_part"] is not None]
    mean = {
        "axis_ang": _mean([e["axis_ang"] for e in matched]),
        "axis_pos": _mean([e["axis_pos"] for e in matched]),
        "part_motion": _mean([e["part_motion"] for e in matched]),
        "part_motion_deg": _mean([e["part_motion"] for e in matched if e["gt_type"] == REVOLUTE]),
        "part_motion_m": _mean([e["part_motion"] for e in matched if e["gt_type"] == PRISMATIC]),
        "cd_s": cd_s,
        "cd_m": _mean([e["cd_m"] for e in matched]),
        "cd_w": cd_w,
    }
    matched_pred = {k for k, _ in matches}
    n_pred_parts, n_gt_parts = len(movable) + 1, n_gt + 1
    return {
        "joints": joints,
        "mean": mean,
        "cd_s": cd_s,
        "cd_w": cd_w,
        "part_count": {"pred": n_pred_parts, "gt": n_gt_parts, "correct": n_pred_parts == n_gt_parts},
        "missing_gt_parts": [i for i in range(n_gt) if i not in by_gt],
        "extra_pred_parts": [movable[k].child for k in range(len(movable)) if k not in matched_pred],
        "types_correct": bool(all(e["type_correct"] is True for e in joints)),
        "settings": {"n_samples": int(n_samples), "seed": int(seed), "component_filter": bool(filter_components),
                     "component_filter_rule": f"area < {MIN_COMPONENT_FRACTION:g} x largest, per predicted part",
                     "axis_pos_scale": AXIS_POS_SCALE, "cd_scale": CD_SCALE, "gt": str(root)},
    }


# ------------------------------------------------------------------------------------ table
def _fmt(v: float | None, width: int, digits: int = 3) -> str:
    return ("-" if v is None else f"{v:.{digits}f}").rjust(width)


def format_table(result: dict[str, Any]) -> str:
    """A small fixed-width text table of an :func:`evaluate` result."""
    head = (f"{'gt':>3} {'type':<9} {'pred part':<16} {'type ok':<7} {'AxisAng°':>9} {'AxisPos×.1':>10} "
            f"{'PartMotion':>12} {'CD-m':>8}")
    lines = [head, "-" * len(head)]
    for e in result["joints"]:
        ok = "-" if e["type_correct"] is None else ("yes" if e["type_correct"] else "NO")
        pm = "-" if e["part_motion"] is None else (
            f"{e['part_motion']:.3f}°" if e["gt_type"] == REVOLUTE else f"{e['part_motion']:.4f} m")
        lines.append(f"{e['gt_index']:>3} {e['gt_type']:<9} {str(e['pred_part'] or '(missing)'):<16.16} {ok:<7} "
                     f"{_fmt(e['axis_ang'], 9)} {_fmt(e['axis_pos'], 10)} {pm:>12} {_fmt(e['cd_m'], 8)}")
    m = result["mean"]
    lines.append("-" * len(head))
    lines.append(f"{'mean':<39} {_fmt(m['axis_ang'], 9)} {_fmt(m['axis_pos'], 10)} "
                 f"{_fmt(m['part_motion'], 12)} {_fmt(m['cd_m'], 8)}")
    pc = result["part_count"]
    lines.append(f"CD-s {_fmt(result['cd_s'], 0)}   CD-w {_fmt(result['cd_w'], 0)}   "
                 f"parts pred {pc['pred']} / gt {pc['gt']} ({'ok' if pc['correct'] else 'WRONG'})   "
                 f"types {'ok' if result['types_correct'] else 'WRONG'}")
    if result["missing_gt_parts"] or result["extra_pred_parts"]:
        lines.append(f"missing gt parts: {result['missing_gt_parts']}   extra pred parts: {result['extra_pred_parts']}")
    lines.append("Axis Pos x10 (0.1 scene units), CD x1000, both states averaged; part motion ° (revolute) / m (prismatic)")
    return "\n".join(lines)
