"""Time the fast rasterizer against the dense reference, in one process, forward + backward.

    python benchmarks/rasterizer.py              # full run, writes docs/rasterizer.md
    python benchmarks/rasterizer.py --quick      # fewer runs, prints only
    python benchmarks/rasterizer.py --wait-idle 300   # first wait (up to 300 s) for idle CPUs
    python benchmarks/rasterizer.py --against REV     # this tree's rasterizer vs git revision REV's, prints only

Scene: Gaussians on the surface of a 0.8 m box whose centre is 1.5 m in front of the camera,
rotated so that three faces show (the setting of docs/RASTERIZER.md's prototype figures). Timings
are the median of ``--runs`` forward + backward passes (loss = a fixed random weighting of every
output, ``backward()`` to all five parameter tensors) after two warm-up passes; the fast-only
variants compared in one table row take turns run by run. The machine may be
shared: the CPU load seen before and after the run is printed with the table, and only ratios
measured in the same run are meaningful.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from recon.rasterizer import rasterize  # noqa: E402
from recon.rasterizer_reference import rasterize_reference  # noqa: E402

FOV_DEG = 50.0
D = 7  # RGB + 4 part weights


def box_scene(n: int, scale: float, seed: int = 0) -> dict[str, torch.Tensor]:
    """N Gaussians on the faces of a 0.8 m cube centred at (0, 0, 1.5), log-normal scales around ``scale`` m."""
    g = torch.Generator().manual_seed(seed)
    face = torch.randint(0, 6, (n,), generator=g)
    uv = torch.rand(n, 2, generator=g) * 2 - 1
    axis, sign = face // 2, (face % 2).float() * 2 - 1
    p = torch.zeros(n, 3)
    for a in range(3):
        m = axis == a
        others = [b for b in range(3) if b != a]
        p[m, a] = sign[m]
        p[m, others[0]], p[m, others[1]] = uv[m, 0], uv[m, 1]
    means = p * 0.4 + torch.tensor([0.0, 0.0, 1.5])
    return {
        "means": means,
        "quats": torch.randn(n, 4, generator=g),
        "scales": torch.exp(torch.randn(n, 3, generator=g) * 0.3 + math.log(scale)),
        "opacities": torch.sigmoid(torch.randn(n, generator=g)),
        "features": torch.rand(n, D, generator=g),
    }


def camera(size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """World-to-camera (rotated about the box centre by yaw 0.5, pitch 0.4 rad) and K for a square image."""
    f = size / (2 * math.tan(math.radians(FOV_DEG) / 2))
    K = torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    cy, sy, cp, sp = math.cos(0.5), math.sin(0.5), math.cos(0.4), math.sin(0.4)
    R = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ torch.tensor([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    vm = torch.eye(4)
    vm[:3, :3] = R
    centre = torch.tensor([0.0, 0.0, 1.5])
    vm[:3, 3] = centre - R @ centre
    return vm, K


def _one_pass(fn, scene, vm, K, size, up, backward, kw) -> tuple[float, int]:
    leaves = {k: v.clone().requires_grad_(backward) for k, v in scene.items()}
    t0 = time.perf_counter()
    out = fn(**leaves, viewmat=vm, K=K, width=size, height=size, **kw)
    if backward:
        loss = ((out.features * up[0]).sum() + (out.depth * up[1]).sum() + (out.alpha * up[2]).sum()
                + (out.median_depth * up[3]).sum())
        loss.backward()
    return time.perf_counter() - t0, out.num_pairs


def time_runs(configs, scene, vm, K, size, runs) -> list[tuple[float, int]]:
    """Median wall time (ms) and pair count of each ``(fn, backward, kwargs)`` config.

    The configs take turns (round robin, after 2 warm-up rounds), so that a drift in the machine's
    speed during the run hits them alike.
    """
    g = torch.Generator().manual_seed(1)
    up = [torch.randn(size, size, D, generator=g), torch.randn(size, size, generator=g),
          torch.randn(size, size, generator=g), torch.randn(size, size, generator=g)]
    times = [[] for _ in configs]
    pairs = [0] * len(configs)
    for i in range(runs + 2):
        for j, (fn, backward, kw) in enumerate(configs):
            dt, pairs[j] = _one_pass(fn, scene, vm, K, size, up, backward, kw)
            if i >= 2:
                times[j].append(dt)
    return [(statistics.median(t) * 1000.0, n) for t, n in zip(times, pairs)]


def time_run(fn, scene, vm, K, size, runs, backward=True, **kw) -> tuple[float, int]:
    """Median wall time (ms) of ``runs`` passes after 2 warm-ups, and the number of pairs."""
    return time_runs([(fn, backward, kw)], scene, vm, K, size, runs)[0]


def phase_breakdown(scene, vm, K, size, runs) -> tuple[float, float, float, float]:
    """Median ms of: projection forward, pair building, whole forward, whole forward + backward."""
    import recon.rasterizer as R

    leaves = {k: v.clone().requires_grad_(True) for k, v in scene.items()}

    def project():
        return R.project(leaves["means"], leaves["quats"], leaves["scales"], vm, K, size, size, 0.01, 0.3)

    m2, z, conic, cov, valid = project()
    geo = R._pack_geometry(m2, conic, leaves["opacities"]).detach()

    def pairs():
        return R._build_pairs(geo, z.detach(), cov.detach(), valid, size, size, 1e-4, True)

    def med(fn):
        times = []
        for i in range(runs + 2):
            t0 = time.perf_counter()
            fn()
            if i >= 2:
                times.append(time.perf_counter() - t0)
        return statistics.median(times) * 1000.0

    (fwd, _), (fb, _) = time_runs([(rasterize, False, {}), (rasterize, True, {})], scene, vm, K, size, runs)
    return med(project), med(pairs), fwd, fb


def cpu_busy(seconds: float = 1.0) -> float:
    """Percentage of all CPUs busy over ``seconds`` (from /proc/stat; -1 where unavailable)."""
    try:
        def read():
            vals = [int(x) for x in open("/proc/stat").readline().split()[1:]]
            return sum(vals), vals[3] + vals[4]
        t1, i1 = read()
        time.sleep(seconds)
        t2, i2 = read()
        return 100.0 * (1 - (i2 - i1) / max(t2 - t1, 1))
    except OSError:
        return -1.0


class OtherLoad:
    """Share of the machine's CPU time used by *other* processes between ``start()`` and ``stop()``
    (all CPUs' busy time from /proc/stat minus this process's own user + system time)."""

    def _read(self):
        vals = [int(x) for x in open("/proc/stat").readline().split()[1:]]
        t = os.times()
        return sum(vals), sum(vals) - vals[3] - vals[4], (t.user + t.system) * os.sysconf("SC_CLK_TCK")

    def start(self) -> "OtherLoad":
        try:
            self.t0 = self._read()
        except (OSError, ValueError):
            self.t0 = None
        return self

    def stop(self) -> float:
        """Percent of all CPUs' time used by other processes (-1 where unknown)."""
        if self.t0 is None:
            return -1.0
        total, busy, own = (b - a for a, b in zip(self.t0, self._read()))
        return max(0.0, 100.0 * (busy - own) / max(total, 1))


def wait_idle(limit_s: float) -> float:
    start = time.time()
    busy = cpu_busy(2.0)
    while busy > 15 and time.time() - start < limit_s:
        busy = cpu_busy(2.0)
    return busy


def machine_info() -> dict[str, str]:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "threads": str(torch.get_num_threads()),
        "cpu": f"{cpu} ({os.cpu_count()} logical CPUs)",
    }


def rasterizer_at(rev: str):
    """``rasterize`` of ``recon/rasterizer.py`` as it was at git revision ``rev``, imported as its own module."""
    import subprocess
    import types

    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:recon/rasterizer.py"], capture_output=True,
                         text=True, check=True).stdout
    mod = types.ModuleType(f"rasterizer_at_{abs(hash(rev))}")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"{rev}:recon/rasterizer.py", "exec"), mod.__dict__)
    return mod.rasterize


def compare_against(rev: str, runs: int) -> str:
    """Forward + backward of this tree's rasterizer and ``rev``'s on the same scenes, taking turns run by run."""
    old = rasterizer_at(rev)
    lines = [f"| scene | pairs | {rev} (ms) | this tree (ms) | ratio |", "|---|---|---|---|---|"]
    for size, n, scale in ((128, 10000, 0.006), (128, 10000, 0.012), (256, 30000, 0.012)):
        vm, K = camera(size)
        (old_ms, pairs), (new_ms, _) = time_runs([(old, True, {}), (rasterize, True, {})], box_scene(n, scale), vm, K,
                                                 size, runs)
        lines.append(f"| {n:,} x {scale * 1000:.0f} mm, {size} px | {pairs:,} | {old_ms:.1f} | {new_ms:.1f} | "
                     f"{old_ms / new_ms:.2f}x |")
    return "\n".join(lines)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10, help="timed runs per entry (median reported)")
    ap.add_argument("--quick", action="store_true", help="3 runs per entry, do not write docs/rasterizer.md")
    ap.add_argument("--wait-idle", type=float, default=0.0, metavar="S",
                    help="wait up to S seconds for the CPUs to be idle before timing")
    ap.add_argument("--force", action="store_true", help="write the doc even if the CPUs were busy")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "rasterizer.md")
    ap.add_argument("--against", metavar="REV", help="compare with the rasterizer of git revision REV (prints only)")
    args = ap.parse_args(argv)
    runs = 3 if args.quick else args.runs
    if args.wait_idle:
        wait_idle(args.wait_idle)
    if args.against:
        table = compare_against(args.against, runs)
        print(f"{machine_info()['cpu']}, {machine_info()['date']}, median of {runs} forward + backward passes\n\n{table}")
        return table
    info = machine_info()
    busy_before = cpu_busy(1.0)
    others = OtherLoad().start()

    # 1. fast vs dense reference where the reference fits (64 x 64)
    common = []
    vm, K = camera(64)
    for n in (500, 1000, 2000):
        scene = box_scene(n, scale=0.012)
        # one after the other, not in turns: the reference's ~1 GB of temporaries slow down whatever
        # runs right after it (fresh pages from the OS), which would penalise the fast one
        ref_ms, _ = time_run(rasterize_reference, scene, vm, K, 64, runs, min_transmittance=0.0)
        fast_ms, fast_pairs = time_run(rasterize, scene, vm, K, 64, runs, min_transmittance=0.0)
        common.append((n, fast_pairs, ref_ms, fast_ms))

    # 2. the fast one at 128 x 128
    big = []
    vm, K = camera(128)
    for label, scale, n in (("small", 0.006, 5000), ("small", 0.006, 10000), ("small", 0.006, 20000),
                            ("large", 0.012, 10000)):
        scene = box_scene(n, scale=scale)
        (fb_ms, pairs), (fwd_ms, _), (noet_ms, pairs_noet) = time_runs(
            [(rasterize, True, {}), (rasterize, False, {}), (rasterize, True, {"min_transmittance": 0.0})],
            scene, vm, K, 128, runs)
        big.append((label, scale, n, pairs, pairs_noet, fwd_ms, fb_ms, noet_ms))
    phases = phase_breakdown(box_scene(10000, scale=0.006), vm, K, 128, runs)
    other_pct = others.stop()
    busy_after = cpu_busy(1.0)

    lines = [
        f"Measured {info['date']} on {info['cpu']}, {info['platform']}, Python {info['python']}, "
        f"torch {info['torch']}, `torch.get_num_threads()` = {info['threads']}. Other processes used "
        f"{other_pct:.1f}% of the CPUs during the run (CPU busy just before / after: {busy_before:.0f}% / "
        f"{busy_after:.0f}%). Median of {runs} runs after 2 warm-ups, forward + backward unless noted.",
        "",
        "**Fast vs dense reference, 64 x 64, box scene (Gaussian scale ~12 mm), no early termination**",
        "",
        "| Gaussians | pairs | reference (ms) | fast (ms) | reference / fast |",
        "|---|---|---|---|---|",
    ]
    for n, pairs, ref_ms, fast_ms in common:
        lines.append(f"| {n} | {pairs:,} | {ref_ms:.1f} | {fast_ms:.2f} | {ref_ms / fast_ms:.0f}x |")
    lines += [
        "",
        "**Fast, 128 x 128, box scene** (pairs: composited pairs with / without early termination at T < 1e-4)",
        "",
        "| Gaussians | scale | pairs (ET / all) | forward (ms) | forward + backward (ms) | fwd + bwd, no ET (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for label, scale, n, pairs, pairs_noet, fwd_ms, fb_ms, noet_ms in big:
        lines.append(f"| {n:,} | {scale * 1000:.0f} mm ({label}) | {pairs:,} / {pairs_noet:,} | {fwd_ms:.1f} | "
                     f"{fb_ms:.1f} | {noet_ms:.1f} |")
    lines += [
        "",
        "**Where the time goes** (10,000 small Gaussians, 128 x 128, medians of separate runs, so the parts "
        "need not add up exactly)",
        "",
        "| projection, forward | pair list (no grad) | whole forward | whole forward + backward |",
        "|---|---|---|---|",
        "| {:.1f} ms | {:.1f} ms | {:.1f} ms | {:.1f} ms |".format(*phases),
    ]
    table = "\n".join(lines)
    print(table)
    if (other_pct > 5 or max(busy_before, busy_after) > 25) and not args.force:
        print(f"\nother processes used {other_pct:.0f}% of the CPUs during the run: these numbers are not "
              f"representative, {args.out} not written (rerun on an idle machine, or pass --force)", file=sys.stderr)
        return table
    if not args.quick:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(DOC_HEAD + "\n## Measurements\n\n" + table + "\n\n" + DOC_TAIL)
        print(f"\nwrote {args.out}")
    return table


DOC_HEAD = """# The rasterizer (`recon/rasterizer.py`)

A differentiable 3D Gaussian rasterizer in plain PyTorch, built for CPUs, gsplat-like API:

```python
from recon.rasterizer import rasterize
out = rasterize(means, quats, scales, opacities, features, viewmat, K, width, height,
                near=0.01, eps2d=0.3, min_transmittance=1e-4, median_depth=True)
out.features  # [H, W, D]   sum_i T_i a_i f_i
out.depth     # [H, W]      sum_i T_i a_i z_i (not divided by alpha)
out.alpha     # [H, W]      sum_i T_i a_i
out.median_depth  # [H, W]  z where 1 - T first reaches 0.5 (0 if never); None if median_depth=False
out.radii     # [N] int32   footprint half extent in pixels, 0 = culled
out.means2d   # [N, 2]      pixel centres; .grad after backward() = densification gradient (pixels)
out.num_pairs # int         pairs composited (alpha >= 1/255, in front of the early-termination cut)
```

Conventions: OpenCV camera (+Z forward, +Y down), pixel (row i, col j) centred at (j + 0.5, i + 0.5);
per pair `a = min(0.99, o exp(-0.5 d^T Sigma2d^-1 d))`, pairs with `a < 1/255` dropped, sorted front to
back by the camera z of the Gaussian centre; EWA projection with `eps2d` on the 2D covariance and
x/z, y/z clamped to 1.3x the field of view for the Jacobian. `means2d.grad` is in pixels: multiply
column 0 by W/2 and column 1 by H/2 for the NDC-unit gradient that 3DGS's densification threshold
(0.0002) refers to.

## Design: sparse pixel-Gaussian pairs

Tile-padded designs (the CUDA rasterizers' layout) spend nearly all their CPU time on padding
(docs in `/work/shared/docs/RASTERIZER.md`: 25-100x slower). This one only touches the pairs that
matter:

1. **Projection** (autograd, per Gaussian, ~2 ms at 10k).
2. **Pairs, without gradients.** Each visible Gaussian, front to back, is expanded row by row into
   exactly the pixels of its alpha >= 1/255 ellipse `d^T Sigma2d^-1 d <= 2 ln(255 o)` (per row the
   span is solved in closed form, so there are no wasted corner candidates); one *stable* sort on an
   int16 (int32 above 32767 pixels) pixel key groups pairs by pixel and keeps them front to back.
   Alpha, `log T` (a running sum of `log(1 - a)` in float64, segmented by pixel), the weights
   `T a`, the median-depth pair and early termination (`T < min_transmittance`) are all computed here.
3. **Compositing, one autograd node with a hand-written backward.** The weights are a sparse
   [H*W, M] matrix, so the image is one CSR x dense product with the packed payload
   (features, z, 1). The backward is two more sparse products (dL/dpayload, and dL/dweight via
   `sampled_addmm`), a segmented suffix sum for the transmittance terms, the closed-form derivative
   of alpha w.r.t. (u, v, conic, log opacity), and a CSR product that sums it per Gaussian.

What made it fast, beyond the prototype's list:

- CPU `index_add` (autograd's backward of every gather) is serial, and 5x slower still with int32
  indices; MKL's CSR products are parallel and ~10x faster. Hence the incidence matrices.
- The forward of the differentiable pass is free: alpha, T and the weights from step 2 are reused,
  the backward recomputes nothing but cheap elementwise terms.
- `torch.where`/`masked_fill` cost ~1.2 ms per 0.5M elements here against ~0.06 ms for
  `threshold`/`clamp` and ~0.3 ms for multiplying by a bool mask; `log1p` in float64 of values near
  -1 costs 3 ms against 0.4 ms in float32 (the running sum stays float64).
- Early termination either compacts the pair list (when it drops more than a third of the pairs) or
  only sets the dropped pairs' alpha to 0, which removes them from forward and backward alike.
  Unlike the CUDA rasterizers, the pair that takes T below the threshold is still composited (the
  cut is on the transmittance *in front of* a pair), so the dropped tail adds at most
  `min_transmittance * max|f|` to a pixel.
- Pixel spans per row instead of a bounding box: no candidate pairs to test and throw away (a box
  has 27% more candidates for a circle, far more for a thin rotated ellipse).
- Per-pair geometry is never gathered in pixel order. The pairs of one footprint row share their
  Gaussian and dy, so the alpha exponent `(qa dx + qb dy) dx + qc dy^2 + log o` is evaluated in the
  row expansion from four per-row coefficients (read in memory order) and dx, and only alpha is
  permuted into pixel order. The backward needs, per row, only the sums of `de`, `de dx` and
  `de dx^2` (one CSR product over (1, dx, dx^2)), then a sum of rows per Gaussian. This replaced a
  [P, 6] gather of the Gaussians' parameters and a [P, 2] pixel-centre difference in pixel order,
  and a [P, 6] per-pair derivative in the backward; with int32 indices throughout (the CSR products
  take them; int64 doubled the index traffic) it took forward + backward from 37.1 / 85.3 / 1054 ms
  to 32.3 / 52.5 / 727 ms at 10k x 6 mm and 10k x 12 mm Gaussians (128 px) and 30k x 12 mm (256 px)
  on this 2-core VM, 2026-12-18 (`python benchmarks/rasterizer.py --against ce22183`: both in one
  process, taking turns). The more pairs per Gaussian, the larger the gain: memory traffic is the cost.

On CUDA the same code runs with `index_add`/`index_select` in place of the CSR products (untested
here: this machine has no GPU; `tests/test_rasterizer.py::test_cuda_matches_cpu` checks it where
one exists).

Limits: no gradients to `viewmat` or `K`; a Gaussian whose footprint covers the whole image adds
H*W pairs (peak memory was ~240 bytes per pair before the per-row geometry, less now; all pairs are materialised at once: 3.9M pairs
(20k large Gaussians at 256 x 256) peaked at ~0.9 GB); early termination only
saves time when it drops a large share of the pairs (in the scenes below it drops 1-12% and costs as
much as it saves).
"""

DOC_TAIL = """Reading the numbers: the 128 x 128 "small" rows have ~20 pairs per Gaussian, like the prototype
in `/work/shared/docs/RASTERIZER.md` (28 / 40 / 63 ms at 5k / 10k / 20k, ~0.2M pairs at 10k); the
"large" row has ~2.5x more pairs per Gaussian. The reference is dense (every pixel x every Gaussian),
so its cost grows with H*W*N while the fast one grows with the number of pairs.

Reproduce: `python benchmarks/rasterizer.py` (add `--wait-idle 300` on a shared machine; the
script does not overwrite this file when other processes took more than 5% of the CPUs during the
run, since on a busy 2-core machine torch slows down 10-400x). Tests:
`python -m pytest -q tests/test_rasterizer.py` (outputs and gradients against the reference,
closed form for one Gaussian, float64 gradcheck).
"""


if __name__ == "__main__":
    main()
