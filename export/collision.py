"""Convex collision geometry per part: CoACD in a subprocess, cached, with a reported fallback.

Each part is decomposed on its own (never the whole object: hulls would bridge parts and glue a
drawer to its cabinet). Every returned piece is a convex hull, so every simulator accepts it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from export.options import CollisionOptions
from twin.errors import InputError

MIN_PIECE_VOLUME = 1e-10  # m^3; smaller pieces are slivers that give simulators nothing but trouble


@dataclass
class Decomposition:
    """Convex pieces of one part, in the same frame as the input mesh.

    Attributes:
        hulls: convex, outward-oriented pieces.
        method: ``coacd``, ``hull`` (asked for), or ``hull-fallback`` (CoACD failed; see ``note``).
        note: why a fallback happened.
        seconds: wall time of the decomposition (0 when read from the cache).
        cached: read from the cache.
    """

    hulls: list[trimesh.Trimesh]
    method: str
    note: str | None = None
    seconds: float = 0.0
    cached: bool = False

    @property
    def volume(self) -> float:
        return float(sum(h.volume for h in self.hulls))


def convex_pieces(raw: list[tuple[np.ndarray, np.ndarray]]) -> list[trimesh.Trimesh]:
    """Hull every raw piece (so it is convex and closed) and drop slivers."""
    out = []
    for v, f in raw:
        if len(v) < 4:
            continue
        try:
            h = trimesh.Trimesh(vertices=v, faces=f, process=True).convex_hull
        except Exception:  # noqa: BLE001 - qhull raises on coplanar input
            continue
        if h.volume > MIN_PIECE_VOLUME and h.is_watertight:
            out.append(h)
    return out


def part_hull(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """The convex hull of a part; a flat or empty part is an input error."""
    try:
        h = mesh.convex_hull
    except Exception:  # noqa: BLE001
        h = None
    if h is None or h.volume <= MIN_PIECE_VOLUME:
        raise InputError(None, f"part {name!r} is degenerate: its mesh encloses no volume "
                               f"(flat, a line or a point); it cannot get collision geometry or mass")
    return h


def cache_key(mesh: trimesh.Trimesh, kwargs: dict) -> str:
    import coacd

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    h.update(json.dumps(kwargs, sort_keys=True).encode())
    h.update(getattr(coacd, "__version__", "coacd").encode())
    return h.hexdigest()[:32]


def _load_npz(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    data = np.load(path)
    return [(data[f"v{k}"], data[f"f{k}"]) for k in range(int(data["count"]))]


def save_pieces(path: Path, pieces: list[trimesh.Trimesh], **extra) -> None:
    """Convex pieces (and ``extra`` arrays) as one .npz, atomically: a reader never sees half an entry."""
    arrays = dict(extra)
    for k, p in enumerate(pieces):
        arrays[f"v{k}"], arrays[f"f{k}"] = np.asarray(p.vertices), np.asarray(p.faces)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, count=len(pieces), **arrays)
    os.replace(tmp, path)


def load_pieces(path: Path) -> tuple[list[trimesh.Trimesh], dict]:
    """What :func:`save_pieces` wrote: the pieces as they were (not re-hulled) and the other arrays."""
    with np.load(path) as data:
        pieces = [trimesh.Trimesh(data[f"v{k}"], data[f"f{k}"], process=False) for k in range(int(data["count"]))]
        return pieces, {k: data[k] for k in data.files if not (k[0] in "vf" and k[1:].isdigit()) and k != "count"}


WORKER = ["-m", "export.coacd_worker"]  # python arguments that run one decomposition: IN.npz OUT.npz follow
_WORKERS: set[subprocess.Popen] = set()
_WORKERS_LOCK = threading.Lock()
_STOPPING = threading.Event()  # set by kill_workers: no new worker starts, no crash is retried


def _run_worker(cmd: list[str], timeout_s: float) -> tuple[int | None, str]:
    """Run a CoACD worker; (exit code, stderr), or (None, stderr) when it ran past ``timeout_s`` and was killed.

    Live workers are registered so :func:`kill_workers` can end them: CoACD's native loop does not
    return to Python to notice a signal, so an interrupted export must kill them itself.
    """
    env = dict(os.environ, OMP_NUM_THREADS="1")
    # Started and registered under the lock, so a worker either exists before kill_workers looks
    # (and is killed) or starts after it and is killed at once.
    with _WORKERS_LOCK:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                                cwd=str(Path(__file__).resolve().parent.parent), start_new_session=True)
        _WORKERS.add(proc)
        if _STOPPING.is_set():
            proc.kill()
    try:
        _, err = proc.communicate(timeout=timeout_s)
        return proc.returncode, err.decode(errors="replace")
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        return None, err.decode(errors="replace")
    finally:
        with _WORKERS_LOCK:
            _WORKERS.discard(proc)


def kill_workers() -> None:
    """Kill every running CoACD worker (on an interrupt)."""
    _STOPPING.set()
    with _WORKERS_LOCK:
        for proc in list(_WORKERS):
            with contextlib.suppress(ProcessLookupError):
                proc.kill()


def decompose(mesh: trimesh.Trimesh, name: str, opts: CollisionOptions) -> Decomposition:
    """Decompose one part. CoACD runs in a child process with a timeout; failures fall back to the hull."""
    hull = part_hull(mesh, name)
    if opts.method == "hull":
        return Decomposition([hull], "hull")
    if opts.method == "mesh":
        return Decomposition([mesh], "mesh")
    # The key is the part's own mesh and every setting the result depends on, so a hit skips the
    # decimation too; an entry holds the final convex pieces, read back as they are.
    settings = {k: v for k, v in asdict(opts).items() if k not in ("method", "timeout_s", "jobs", "cache_dir")}
    key = cache_key(mesh, {"settings": settings, "entry": "convex pieces"})
    cached = opts.cache_dir / f"{key}.npz" if opts.cache_dir else None
    if cached is not None and cached.exists():
        try:
            pieces = load_pieces(cached)[0]
            if pieces:
                return Decomposition(pieces, "coacd", cached=True)
        except Exception:  # noqa: BLE001 - a corrupt cache entry is recomputed
            pass
    if len(mesh.faces) > opts.max_input_faces:
        from twin.meshes import simplify

        mesh = simplify(mesh, opts.max_input_faces)
    kwargs = opts.coacd_kwargs(closed=bool(mesh.is_watertight and mesh.is_winding_consistent))
    t0 = time.perf_counter()
    notes = []
    # A crash (CoACD segfaults on some thin-walled closed meshes) is retried once with CoACD's
    # manifold pre-processing and another seed before the part falls back to one hull; a timeout
    # is not retried (it would only double the wait).
    attempts = [kwargs, {**kwargs, "preprocess_mode": "on", "seed": int(kwargs.get("seed", 0)) + 1}]
    with tempfile.TemporaryDirectory(prefix="twin-coacd-") as tmp:
        for k, kw in enumerate(attempts):
            if _STOPPING.is_set():
                notes.append("interrupted")
                break
            src, dst = Path(tmp) / f"in{k}.npz", Path(tmp) / f"out{k}.npz"
            np.savez(src, vertices=np.asarray(mesh.vertices, np.float64), faces=np.asarray(mesh.faces, np.int64),
                     kwargs=json.dumps(kw))
            code, err = _run_worker([sys.executable, *WORKER, str(src), str(dst)], opts.timeout_s)
            if code is None:
                notes.append(f"CoACD ran longer than {opts.timeout_s:g} s")
                break
            if code != 0:
                notes.append(f"CoACD exited with code {code}: {err.strip()[-300:]}")
                continue
            pieces = convex_pieces(_load_npz(dst))
            if not pieces:
                notes.append("CoACD returned no usable convex piece")
                continue
            if cached is not None:
                save_pieces(cached, pieces)
            note = f"{notes[0]}; retried with pre-processing on" if notes else None
            return Decomposition(pieces, "coacd", note=note, seconds=time.perf_counter() - t0)
    return Decomposition([hull], "hull-fallback", note="; ".join(notes), seconds=time.perf_counter() - t0)


def decompose_all(meshes: dict[str, trimesh.Trimesh], opts: CollisionOptions,
                  progress: Callable[[str, Decomposition], None] | None = None) -> dict[str, Decomposition]:
    """Decompose every part, several at once (each CoACD run is single-threaded)."""
    for name, m in meshes.items():
        part_hull(m, name)  # fail fast on a degenerate part, before any slow work
    _STOPPING.clear()
    jobs = opts.jobs or os.cpu_count() or 1
    out: dict[str, Decomposition] = {}
    # Largest parts first so the slowest decompositions start early.
    order = sorted(meshes, key=lambda n: -len(meshes[n].faces))
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {n: pool.submit(decompose, meshes[n], n, opts) for n in order}
        try:
            for n in order:
                out[n] = futures[n].result()
                if progress:
                    progress(n, out[n])
        except BaseException:  # an error or an interrupt: no worker may outlive the export
            pool.shutdown(wait=False, cancel_futures=True)
            kill_workers()
            raise
    return {n: out[n] for n in meshes}


# ---------------------------------------------------------------------------------------- carving
def _overlap_volume(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    import manifold3d as mf

    if np.any(a.bounds[0] > b.bounds[1]) or np.any(b.bounds[0] > a.bounds[1]):
        return 0.0

    # Both are convex: rebuilding each from its points always gives a valid manifold, where the
    # pieces' own triangles (slivers of a real model's hulls, float32-rounded) may not be one.
    def man(m):
        return mf.Manifold.hull_points(np.asarray(m.vertices, np.float64))

    return float((man(a) ^ man(b)).volume())


def _planes(cutter: trimesh.Trimesh) -> list[tuple[np.ndarray, np.ndarray]]:
    """The distinct face planes (point, outward normal) of a convex mesh, in face order."""
    normals = np.asarray(cutter.face_normals)
    points = np.asarray(cutter.vertices)[np.asarray(cutter.faces)[:, 0]]
    key = np.round(np.column_stack([normals, np.einsum("ij,ij->i", normals, points)]), 5)
    first = np.sort(np.unique(key, axis=0, return_index=True)[1])
    return [(points[i], normals[i]) for i in first]


def _grown(cutter: trimesh.Trimesh, clearance: float) -> trimesh.Trimesh:
    """The convex ``cutter`` with every face plane moved out by ``clearance`` (m): the same planes,
    so it splits a piece no more often. (Moving vertices along their normals, which average faces
    of any size, left a long swept hull's small faces well under the clearance.)"""
    from scipy.spatial import HalfspaceIntersection

    planes = _planes(cutter)
    # scipy's half-spaces are A x + b <= 0: n . x - (n . p + clearance) <= 0
    halfspaces = np.array([[*n, -(float(n @ p) + clearance)] for p, n in planes])
    try:
        corners = HalfspaceIntersection(halfspaces, np.asarray(cutter.vertices.mean(0), float)).intersections
    except Exception:  # noqa: BLE001 - a degenerate cutter (a sliver): grow its bounding box instead
        lo, hi = cutter.bounds
        return trimesh.creation.box(bounds=[lo - clearance, hi + clearance])
    return hull_mesh(corners)


MIN_CARVED_THICKNESS = 5e-4  # m: thinner remnants of a carved piece are slivers, dropped
MIN_CARVED_VOLUME = 1e-8  # m^3 (10 mm^3): smaller remnants are dropped
# A cutter with more face planes than this (a CoACD hull of a scan has 50-200) is replaced by its
# oriented bounding box: each plane can split a piece in two, so a many-faced cutter multiplies
# pieces and time; the box removes a little more than needed, never less.
MAX_CUTTER_PLANES = 12


def _clipped(points: np.ndarray, edges: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Corners of a convex polytope (its corners ``points`` [n, 3] and edges ``edges`` [e, 2]) cut to
    ``normal . x <= offset``: the corners on that side and the points where edges cross the plane."""
    s = points @ normal - offset
    a, b = edges[:, 0], edges[:, 1]
    cross = s[a] * s[b] < 0
    t = (s[a[cross]] / (s[a[cross]] - s[b[cross]]))[:, None]
    return np.vstack([points[s <= 0], points[a[cross]] + t * (points[b[cross]] - points[a[cross]])])


@dataclass
class _Polytope:
    """A convex polytope: corners [n, 3] (m), outward triangles [f, 3] and edges [e, 2] into them,
    volume (m^3) and surface area (m^2)."""

    corners: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    volume: float
    area: float

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.corners, self.faces, process=False)


def hull_mesh(points: np.ndarray) -> trimesh.Trimesh:
    """The convex hull of ``points`` [n, 3] as a closed, outward-wound mesh (qhull directly: several
    times faster than ``trimesh.convex.convex_hull``, which also repairs and merges); a flat set
    goes through trimesh."""
    poly = _polytope(np.asarray(points, np.float64))
    return poly.mesh() if poly is not None else trimesh.convex.convex_hull(points)


def _polytope(points: np.ndarray) -> _Polytope | None:
    """The convex hull of ``points`` [n, 3], or None when it is flat (or fewer than 4 points)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return None
    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    index = np.full(len(points), -1)
    index[h.vertices] = np.arange(len(h.vertices))
    tri = index[h.simplices]
    corners = points[h.vertices]
    # qhull's facet normals point outward; wind each triangle to agree with its facet's normal
    u, v = corners[tri[:, 1]] - corners[tri[:, 0]], corners[tri[:, 2]] - corners[tri[:, 0]]
    flip = np.einsum("ij,ij->i", np.cross(u, v), h.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    pairs = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    edges = pairs[np.unique(pairs[:, 0] * len(corners) + pairs[:, 1], return_index=True)[1]]
    return _Polytope(corners, tri, edges, float(h.volume), float(h.area))


def carve(piece: trimesh.Trimesh, cutter: trimesh.Trimesh, min_volume: float = MIN_CARVED_VOLUME) -> list[trimesh.Trimesh]:
    """``piece`` minus ``cutter`` (both convex) as convex pieces.

    The piece is split by each face plane of the cutter in turn: what lies outside a plane is kept,
    the rest goes on to the next plane, and what is left inside every plane (the overlap) is dropped.
    Both sides of a plane are convex, so each is the hull of the corners on its side and the points
    where the edges cross the plane. Remnants thinner than :data:`MIN_CARVED_THICKNESS` (2 V / A)
    are dropped too: simulators' penetration solvers misbehave on slivers.
    """
    out = []
    rest = _Polytope(np.asarray(piece.vertices, np.float64), np.asarray(piece.faces), np.asarray(piece.edges_unique),
                     float(piece.volume), float(piece.area))
    for origin, normal in _planes(cutter):
        offset = float(normal @ origin)
        outside = _polytope(_clipped(rest.corners, rest.edges, -normal, -offset))
        if (outside is not None and outside.volume > max(min_volume, MIN_PIECE_VOLUME)
                and 2 * outside.volume / outside.area > MIN_CARVED_THICKNESS):
            out.append(outside.mesh())
        inside = _polytope(_clipped(rest.corners, rest.edges, normal, offset))
        if inside is None or inside.volume <= 0:
            return out
        rest = inside
    return out


def carve_pieces(pieces: list[trimesh.Trimesh], cutters: list[trimesh.Trimesh],
                 min_overlap: float = 1e-9, clearance: float = 0.0) -> tuple[list[trimesh.Trimesh], int]:
    """Remove from ``pieces`` everything inside any of ``cutters`` (overlaps above ``min_overlap`` m^3).

    ``clearance`` (m) grows each cutter first, leaving that gap: PyBullet's self-collision turns
    two siblings resting 2 mm into each other into a blow-up (seen on reconstructed fridge doors).
    Returns the new pieces and how many overlaps were carved.
    """
    carved = 0
    boxes = np.array([p.bounds for p in pieces]).reshape(-1, 2, 3)  # [n, 2, 3] each piece's (min, max) corner

    def touching(lo, hi):
        return np.all(boxes[:, 0] <= hi, axis=1) & np.all(lo <= boxes[:, 1], axis=1)

    for cutter in cutters:
        # A cutter whose box (grown by the clearance) touches no piece's box cuts nothing: most
        # pairs of an object's parts are far apart, and the exact tests below cost far more.
        if not touching(cutter.bounds[0] - clearance, cutter.bounds[1] + clearance).any():
            continue
        if len(_planes(cutter)) > MAX_CUTTER_PLANES:
            cutter = cutter.bounding_box_oriented.to_mesh()
        if clearance > 0:
            cutter = _grown(cutter, clearance)
        near = touching(*cutter.bounds)
        nxt, nxt_boxes = [], []
        for p, box, t in zip(pieces, boxes, near):
            if t and _overlap_volume(p, cutter) > min_overlap:
                cut = carve(p, cutter)
                nxt += cut
                nxt_boxes += [q.bounds for q in cut]
                carved += 1
            else:
                nxt.append(p)
                nxt_boxes.append(box)
        pieces, boxes = nxt, np.array(nxt_boxes).reshape(-1, 2, 3)
    return pieces, carved
