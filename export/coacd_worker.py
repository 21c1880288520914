"""Runs CoACD on one mesh in its own process, so that a CoACD crash or hang cannot take twin down.

Usage: ``python -m export.coacd_worker IN.npz OUT.npz`` where IN holds ``vertices`` (N,3),
``faces`` (M,3) and ``kwargs`` (a JSON string of ``coacd.run_coacd`` arguments); OUT receives
``v{k}``/``f{k}`` arrays per convex piece and ``count``.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(argv: list[str]) -> int:
    src, dst = argv
    data = np.load(src)
    import coacd

    coacd.set_log_level("error")
    kwargs = json.loads(str(data["kwargs"]))
    pieces = coacd.run_coacd(coacd.Mesh(data["vertices"], data["faces"]), **kwargs)
    out = {"count": np.array(len(pieces))}
    for k, (v, f) in enumerate(pieces):
        out[f"v{k}"] = np.asarray(v, np.float64)
        out[f"f{k}"] = np.asarray(f, np.int64)
    np.savez(dst, **out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
