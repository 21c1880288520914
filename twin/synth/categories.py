"""Procedural articulated object categories for ``twin synth``.

Each generator takes a random generator and the total part count (the static base included, as in
the paper's tables) and fills an :class:`ObjectBuilder`. Sizes are in metres and drawn from ranges
typical of real furniture and appliances; walls are thin (1-3 cm) and fronts carry handles.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from twin.synth.builder import Cell, ObjectBuilder
from twin.synth.shapes import Solid, bar_handle, open_box

GAP = 0.003  # clearance between moving parts and their housing (m)
FRONT = np.array([0.0, -1.0, 0.0])
UP = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------- shared furniture pieces
def cabinet_body(s: Solid, x0, x1, y0, y1, z0, z1, rows: list[float], cols_per_row: list[int], t: float,
                 open_cells: bool = True) -> list[Cell]:
    """Solid block [x0,x1]x[y0,y1]x[z0,z1] with a grid of front compartments cut into it.

    ``rows`` are the row heights from the bottom (they must sum to at most z1 - z0 - t); each row
    has ``cols_per_row[r]`` equal cells. Walls and dividers are ``t`` thick; the back wall too.
    """
    s.box([x0, y0, z0], [x1, y1, z1])
    cells = []
    z = z0 + t
    for h, ncol in zip(rows, cols_per_row):
        w = (x1 - x0 - t) / ncol
        for c in range(ncol):
            cx0 = x0 + t + c * w
            cell = Cell(x0=cx0, x1=cx0 + w - t, z0=z, z1=z + h - t, y_front=y0, y_back=y1 - t, divider=t)
            s.box([cell.x0, y0 - 0.01, cell.z0], [cell.x1, cell.y_back, cell.z1], cut=True)
            cells.append(cell)
        z += h
    return cells


def front_panel_extent(cell: Cell) -> tuple[float, float, float, float]:
    """x0, x1, z0, z1 of a front covering the opening and half of each surrounding divider."""
    h = cell.divider / 2.0
    return cell.x0 - h + GAP, cell.x1 + h - GAP, cell.z0 - h + GAP, cell.z1 + h - GAP


def add_drawer(b: ObjectBuilder, cell: Cell, name: str = "drawer", front_t: float = 0.018,
               wall: float = 0.012, handle: bool = True, travel: float = 0.85) -> str:
    """A drawer (front panel, open-top tray, bar handle) sliding out of ``cell`` along -Y."""
    fx0, fx1, fz0, fz1 = front_panel_extent(cell)
    yf = cell.y_front - GAP
    s = Solid().box([fx0, yf - front_t, fz0], [fx1, yf, fz1])
    depth = (cell.y_back - cell.y_front) * 0.92
    tray_top = cell.z1 - GAP - 0.01
    open_box([cell.x0 + GAP, yf - 0.002, cell.z0 + GAP], [cell.x1 - GAP, cell.y_front + depth, tray_top], wall, "+z", s)
    if handle:
        hl = min(0.6 * (fx1 - fx0), 0.25)
        bar_handle(s, [(fx0 + fx1) / 2, yf - front_t, (fz0 + fz1) / 2 + 0.15 * (fz1 - fz0)], hl, "x", FRONT)
    part = b.add_part(name, s)
    b.prismatic(part, FRONT, travel * depth)
    return part


def add_door(b: ObjectBuilder, cell: Cell, hinge: str, name: str = "door", front_t: float = 0.02,
             upper: float | None = None, handle: bool = True) -> str:
    """A door covering ``cell``, hinged on its ``hinge`` edge (left, right, bottom, top), opening outward."""
    fx0, fx1, fz0, fz1 = front_panel_extent(cell)
    yf = cell.y_front - GAP
    s = Solid().box([fx0, yf - front_t, fz0], [fx1, yf, fz1])
    y_out = yf - front_t
    if handle:
        hl = min(0.5 * (fz1 - fz0), 0.3) if hinge in ("left", "right") else min(0.5 * (fx1 - fx0), 0.3)
        inset = 0.05
        if hinge == "left":
            centre, along = [fx1 - inset, y_out, (fz0 + fz1) / 2], "z"
        elif hinge == "right":
            centre, along = [fx0 + inset, y_out, (fz0 + fz1) / 2], "z"
        elif hinge == "bottom":
            centre, along = [(fx0 + fx1) / 2, y_out, fz1 - inset], "x"
        else:
            centre, along = [(fx0 + fx1) / 2, y_out, fz0 + inset], "x"
        bar_handle(s, centre, hl, along, FRONT)
    part = b.add_part(name, s)
    # Hinge on the panel's outer front edge, so the panel never sweeps into its neighbours.
    origin, free = {
        "left": ([fx0, y_out, fz0], [1.0, 0, 0]),
        "right": ([fx1, y_out, fz0], [-1.0, 0, 0]),
        "bottom": ([fx0, y_out, fz0], [0, 0, 1.0]),
        "top": ([fx0, y_out, fz1], [0, 0, -1.0]),
    }[hinge]
    if upper is None:
        upper = b.rng.uniform(1.45, 1.9) if hinge in ("left", "right") else b.rng.uniform(1.2, 1.5)
    b.revolute(part, origin, free, FRONT, upper)
    return part


def _split_rows(rng, total: float, n: int, lo: float = 0.6, hi: float = 1.4) -> list[float]:
    w = rng.uniform(lo, hi, size=n)
    return list(total * w / w.sum())


# ---------------------------------------------------------------------- categories
def storage(b: ObjectBuilder, n: int) -> None:
    """Storage furniture: a grid of drawers and doors (2-20 parts)."""
    rng, m = b.rng, n - 1
    cols_opts = [c for c in range(1, 6) if c <= m and math.ceil(m / c) <= 6]
    cols = int(rng.choice(cols_opts))
    nrows = math.ceil(m / cols)
    per_row = [cols] * nrows
    cell_w = rng.uniform(0.3, 0.5)
    W = cols * cell_w
    D = rng.uniform(0.38, 0.55)
    t = rng.uniform(0.015, 0.022)
    heights = [rng.uniform(0.16, 0.4) for _ in range(nrows)]
    plinth = rng.uniform(0.03, 0.08)
    H = plinth + sum(heights) + t
    s = Solid()
    cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, plinth, H, heights, per_row, t)
    s.box([-W / 2 + 0.02, -D / 2 + 0.03, 0.0], [W / 2 - 0.02, D / 2 - 0.02, plinth + 0.001])
    b.add_part("base", s)
    order = rng.permutation(len(cells))[:m]
    for k, ci in enumerate(sorted(order)):
        cell = cells[ci]
        tall = cell.z1 - cell.z0 > 0.28
        if rng.uniform() < (0.65 if tall else 0.25):
            add_door(b, cell, rng.choice(["left", "right"]), name=f"door_{k}")
        else:
            add_drawer(b, cell, name=f"drawer_{k}")


def table(b: ObjectBuilder, n: int) -> None:
    """Table with a row of drawers under the top (2-5 parts)."""
    rng, m = b.rng, n - 1
    W, D, H = rng.uniform(0.9, 1.5), rng.uniform(0.55, 0.8), rng.uniform(0.7, 0.78)
    top_t, leg = rng.uniform(0.025, 0.04), rng.uniform(0.04, 0.06)
    apron_h = rng.uniform(0.12, 0.18)
    s = Solid().box([-W / 2, -D / 2, H - top_t], [W / 2, D / 2, H])
    for sx in (-1, 1):
        for sy in (-1, 1):
            x = sx * (W / 2 - 0.03) - (leg if sx > 0 else 0)
            y = sy * (D / 2 - 0.03) - (leg if sy > 0 else 0)
            s.box([x, y, 0.0], [x + leg, y + leg, H - top_t + 0.001])
    inset = 0.03 + leg
    cells = cabinet_body(s, -W / 2 + inset, W / 2 - inset, -D / 2 + 0.03, D / 2 - inset, H - top_t - apron_h,
                         H - top_t + 0.001, [apron_h - 0.015], [m], 0.015)
    b.add_part("base", s)
    for k, cell in enumerate(cells):
        add_drawer(b, cell, name=f"drawer_{k}")


def fridge(b: ObjectBuilder, n: int) -> None:
    """Fridge: one door; fridge + freezer doors; or French doors over a freezer drawer (2-4 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.55, 0.85), rng.uniform(0.6, 0.72), rng.uniform(1.4, 1.9)
    t = rng.uniform(0.03, 0.05)
    s = Solid()
    hinge = rng.choice(["left", "right"])
    if n == 2:
        cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.05, H, [H - 0.05 - t], [1], t)
        b.add_part("base", s)
        add_door(b, cells[0], hinge, "door")
    elif n == 3:
        split = rng.uniform(0.3, 0.4)
        rows = [(H - 0.05 - t) * (1 - split), (H - 0.05 - t) * split]
        cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.05, H, rows, [1, 1], t)
        b.add_part("base", s)
        add_door(b, cells[0], hinge, "fridge_door")
        add_door(b, cells[1], hinge, "freezer_door")
    else:
        rows = [(H - 0.05 - t) * 0.3, (H - 0.05 - t) * 0.7]
        cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.05, H, rows, [1, 2], t)
        b.add_part("base", s)
        add_drawer(b, cells[0], "freezer_drawer", travel=0.7)
        add_door(b, cells[1], "left", "left_door")
        add_door(b, cells[2], "right", "right_door")


def oven(b: ObjectBuilder, n: int) -> None:
    """Oven: a bottom-hinged door, optionally a storage drawer below (2-3 parts)."""
    rng = b.rng
    W, D = rng.uniform(0.55, 0.76), rng.uniform(0.55, 0.65)
    drawer_h = rng.uniform(0.12, 0.16) if n == 3 else 0.0
    oven_h = rng.uniform(0.45, 0.6)
    t = 0.03
    H = 0.04 + drawer_h + oven_h + 0.12 + t
    s = Solid()
    rows = ([drawer_h] if n == 3 else []) + [oven_h]
    cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.04, H - 0.12, rows, [1] * len(rows), t)
    s.box([-W / 2, -D / 2 + 0.05, H - 0.12 - 0.001], [W / 2, D / 2, H])  # control panel / cooktop
    s.box([-W / 2 + 0.02, -D / 2 + 0.02, 0.0], [W / 2 - 0.02, D / 2 - 0.02, 0.041])  # plinth
    for k in range(4):  # knobs on the control panel (static)
        x = -W / 2 + (k + 1) * W / 5
        s.cylinder([x, -D / 2 + 0.052, H - 0.06], [x, -D / 2 + 0.02, H - 0.06], 0.018, 16)
    b.add_part("base", s)
    add_door(b, cells[-1], "bottom", "door", upper=rng.uniform(1.3, 1.55))
    if n == 3:
        add_drawer(b, cells[0], "drawer", travel=0.7)


def washer(b: ObjectBuilder, n: int) -> None:
    """Front-loading washer: a round door on a vertical hinge, optionally a detergent drawer (2-3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.58, 0.62), rng.uniform(0.55, 0.65), rng.uniform(0.82, 0.88)
    r = rng.uniform(0.18, 0.22)
    cz = 0.42 * H
    s = Solid().box([-W / 2, -D / 2, 0.0], [W / 2, D / 2, H])
    s.cylinder([0, -D / 2 - 0.01, cz], [0, D / 2 - 0.05, cz], r - 0.02, 32, cut=True)  # drum opening
    cells = []
    if n == 3:
        dw, dh = 0.3 * W, 0.07
        cell = Cell(x0=-W / 2 + 0.04, x1=-W / 2 + 0.04 + dw, z0=H - 0.04 - dh, z1=H - 0.04, y_front=-D / 2,
                    y_back=-D / 2 + 0.3, divider=0.01)
        s.box([cell.x0, -D / 2 - 0.01, cell.z0], [cell.x1, cell.y_back, cell.z1], cut=True)
        cells.append(cell)
    b.add_part("base", s)
    y0 = -D / 2 - GAP
    door = Solid().cylinder([0, y0, cz], [0, y0 - 0.035, cz], r, 32)
    door.cylinder([0, y0 - 0.035, cz], [0, y0 - 0.06, cz], r * 0.75, 32)  # porthole bulge
    door.box([r * 0.6, y0 - 0.07, cz - 0.05], [r * 0.8, y0 - 0.03, cz + 0.05])  # handle lip
    part = b.add_part("door", door)
    b.revolute(part, [-r, y0 - 0.035, cz], [1.0, 0, 0], FRONT, rng.uniform(1.5, 1.9))
    if cells:
        add_drawer(b, cells[0], "detergent_drawer", front_t=0.012, wall=0.008, handle=False, travel=0.6)


def microwave(b: ObjectBuilder, n: int) -> None:
    """Microwave: a side-hinged door over the cavity, control panel beside it (2 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.45, 0.6), rng.uniform(0.32, 0.42), rng.uniform(0.26, 0.34)
    t = 0.02
    s = Solid().box([-W / 2, -D / 2, 0.0], [W / 2, D / 2, H])
    cav_w = 0.7 * W
    cell = Cell(x0=-W / 2 + t, x1=-W / 2 + cav_w, z0=t, z1=H - t, y_front=-D / 2, y_back=D / 2 - t, divider=t)
    s.box([cell.x0, -D / 2 - 0.01, cell.z0], [cell.x1, cell.y_back, cell.z1], cut=True)
    for k in range(3):  # buttons
        z = H * (0.3 + 0.2 * k)
        s.cylinder([W / 2 - 0.08, -D / 2 + 0.002, z], [W / 2 - 0.08, -D / 2 - 0.01, z], 0.012, 16)
    b.add_part("base", s)
    add_door(b, cell, "left", "door", front_t=0.025)


def dishwasher(b: ObjectBuilder, n: int) -> None:
    """Dishwasher: a bottom-hinged door, optionally an upper rack on rails (2-3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.45, 0.6), rng.uniform(0.55, 0.62), rng.uniform(0.8, 0.86)
    t = 0.025
    s = Solid()
    cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.08, H, [H - 0.08 - t], [1], t)
    b.add_part("base", s)
    add_door(b, cells[0], "bottom", "door", upper=rng.uniform(1.35, 1.55))
    if n == 3:
        c = cells[0]
        z0 = c.z0 + 0.55 * (c.z1 - c.z0)
        rack = open_box([c.x0 + 0.01, c.y_front + 0.04, z0], [c.x1 - 0.01, c.y_back - 0.03, z0 + 0.12], 0.01, "+z")
        part = b.add_part("rack", rack)
        b.prismatic(part, FRONT, 0.2)


def laptop(b: ObjectBuilder, n: int) -> None:
    """Laptop: a lid hinged at the back edge of the base (2 parts)."""
    rng = b.rng
    W, D = rng.uniform(0.3, 0.4), rng.uniform(0.21, 0.28)
    hb, hl = rng.uniform(0.014, 0.02), rng.uniform(0.006, 0.01)
    s = Solid().box([-W / 2, -D / 2, 0.0], [W / 2, D / 2, hb])
    s.box([-W / 2 + 0.02, -D / 2 + 0.08, hb - 0.002], [W / 2 - 0.02, D / 2 - 0.02, hb + 0.0005], cut=True)  # keyboard well
    b.add_part("base", s)
    z0 = hb + GAP
    lid = Solid().box([-W / 2, -D / 2, z0], [W / 2, D / 2, z0 + hl])
    part = b.add_part("lid", lid)
    b.revolute(part, [0.0, D / 2, z0], [0, -1.0, 0], UP, rng.uniform(1.9, 2.3))


def box(b: ObjectBuilder, n: int) -> None:
    """Box: a lid hinged at the back, or two flaps hinged at the sides (2-3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.25, 0.6), rng.uniform(0.2, 0.45), rng.uniform(0.15, 0.4)
    t = rng.uniform(0.006, 0.015)
    b.add_part("base", open_box([-W / 2, -D / 2, 0.0], [W / 2, D / 2, H], t, "+z"))
    z0 = H + GAP
    if n == 2:
        part = b.add_part("lid", Solid().box([-W / 2, -D / 2, z0], [W / 2, D / 2, z0 + t]))
        b.revolute(part, [0.0, D / 2, z0], [0, -1.0, 0], UP, rng.uniform(1.6, 2.2))
    else:
        for side, sgn in (("left", -1.0), ("right", 1.0)):
            x_out = sgn * W / 2
            lo = [min(x_out, sgn * GAP), -D / 2, z0]
            hi = [max(x_out, sgn * GAP), D / 2, z0 + t]
            part = b.add_part(f"{side}_flap", Solid().box(lo, hi))
            b.revolute(part, [x_out, 0.0, z0], [-sgn, 0, 0], UP, rng.uniform(1.6, 2.4))


def door(b: ObjectBuilder, n: int) -> None:
    """Door: a frame standing on the floor and a hinged leaf with a lever handle (2 parts)."""
    rng = b.rng
    W, H, T = rng.uniform(0.75, 0.95), rng.uniform(1.95, 2.15), rng.uniform(0.1, 0.14)
    post = rng.uniform(0.05, 0.08)
    s = Solid().box([-W / 2 - post, -T / 2, 0.0], [-W / 2, T / 2, H + post])
    s.box([W / 2, -T / 2, 0.0], [W / 2 + post, T / 2, H + post])
    s.box([-W / 2 - 0.0005, -T / 2, H], [W / 2 + 0.0005, T / 2, H + post])
    b.add_part("base", s)
    leaf_t = rng.uniform(0.035, 0.045)
    y1 = -T / 2 + 0.02 + leaf_t
    leaf = Solid().box([-W / 2 + GAP, y1 - leaf_t, 0.01], [W / 2 - GAP, y1, H - GAP])
    bar_handle(leaf, [W / 2 - 0.08, y1 - leaf_t, 1.0], 0.14, "x", FRONT, depth=0.05)
    part = b.add_part("leaf", leaf)
    b.revolute(part, [-W / 2 + GAP, y1 - leaf_t, 0.0], [1.0, 0, 0], FRONT, rng.uniform(1.4, 1.8))


def window(b: ObjectBuilder, n: int) -> None:
    """Window: a frame with a casement, or sliding sashes in two tracks (2-3 parts)."""
    rng = b.rng
    W, H, T = rng.uniform(0.8, 1.4), rng.uniform(0.8, 1.3), rng.uniform(0.1, 0.14)
    f = rng.uniform(0.05, 0.07)
    s = Solid().box([-W / 2, -T / 2, 0.0], [W / 2, T / 2, H])
    s.box([-W / 2 + f, -T / 2 - 0.01, f], [W / 2 - f, T / 2 + 0.01, H - f], cut=True)
    sash_t = 0.03
    yb = -T / 2 + 0.015  # back track (the front track is in front of it)
    yf = yb + sash_t + 0.01
    half = (W - 2 * f) / 2

    def sash_solid(x0, x1, y0, y1):
        sw = Solid().box([x0, y0, f + GAP], [x1, y1, H - f - GAP])
        sw.box([x0 + 0.04, y0 - 0.01, f + 0.04], [x1 - 0.04, y1 + 0.01, H - f - 0.04], cut=True)
        mid = (y0 + y1) / 2
        sw.box([x0 + 0.039, mid - 0.003, f + 0.039], [x1 - 0.039, mid + 0.003, H - f - 0.039])  # glass pane
        return sw

    if n == 2 and rng.uniform() < 0.5:
        b.add_part("base", s)
        x0 = -W / 2 + f + GAP
        part = b.add_part("casement", sash_solid(x0, W / 2 - f - GAP, yb, yb + sash_t))
        b.revolute(part, [x0, yb, 0.0], [1.0, 0, 0], FRONT, rng.uniform(1.3, 1.6))
        return
    if n == 2:  # a fixed pane in the front track on the right, part of the frame
        s.merge(sash_solid(W / 2 - f - half - 0.03, W / 2 - f + 0.001, yf, yf + sash_t))
    b.add_part("base", s)
    left = b.add_part("left_sash", sash_solid(-W / 2 + f + GAP, -W / 2 + f + half + 0.03, yb, yb + sash_t))
    b.prismatic(left, [1.0, 0, 0], 0.85 * (half - 0.03))
    if n == 3:
        right = b.add_part("right_sash", sash_solid(W / 2 - f - half - 0.03, W / 2 - f - GAP, yf, yf + sash_t))
        b.prismatic(right, [-1.0, 0, 0], 0.85 * (half - 0.03))


def foldchair(b: ObjectBuilder, n: int) -> None:
    """Folding chair: a frame with a back rest and a seat that folds up about its back edge (2 parts)."""
    rng = b.rng
    W, Ds, hs = rng.uniform(0.4, 0.48), rng.uniform(0.38, 0.45), rng.uniform(0.43, 0.47)
    r = 0.012
    s = Solid()
    yb = Ds / 2 + 0.03
    top = hs + 0.4  # legs end inside the back rest
    for x in (-W / 2, W / 2):
        s.cylinder([x, -Ds / 2, 0.0], [x, yb, top], r, 12)  # front leg leaning back
        s.cylinder([x, yb + 0.12, 0.0], [x, yb, top], r, 12)  # back leg
    s.box([-W / 2 - r, yb - 0.01, hs + 0.2], [W / 2 + r, yb + 0.012, hs + 0.42])  # back rest
    y_bar = yb + 0.12 * (1 - 0.15 / top)  # on the back legs at 15 cm
    s.cylinder([-W / 2, y_bar, 0.15], [W / 2, y_bar, 0.15], r * 0.8, 12)  # cross bar
    b.add_part("base", s)
    st = 0.02
    seat = Solid().box([-W / 2 + r + GAP, -Ds / 2, hs], [W / 2 - r - GAP, Ds / 2 - 0.02, hs + st])
    part = b.add_part("seat", seat)
    b.revolute(part, [0.0, Ds / 2 - 0.02, hs], [0, -1.0, 0], UP, rng.uniform(1.3, 1.5))


def toilet(b: ObjectBuilder, n: int) -> None:
    """Toilet: bowl and tank with a lid (2 parts) or a seat ring and a lid on one hinge line (3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.36, 0.42), rng.uniform(0.5, 0.6), rng.uniform(0.38, 0.42)
    s = Solid().box([-W / 2, -D / 2, 0.0], [W / 2, D / 2 - 0.18, H])
    s.cylinder([0, -0.05, 0.15], [0, -0.05, H + 0.01], W / 2 - 0.05, 24, cut=True)  # bowl
    s.box([-W / 2 - 0.02, D / 2 - 0.18, 0.0], [W / 2 + 0.02, D / 2, H + 0.35])  # tank
    b.add_part("base", s)
    hinge_y = D / 2 - 0.18 - 0.05  # clear of the tank when the seat and lid stand up
    hinge_z = H + GAP  # seat and lid turn about one hinge line
    z = H + GAP
    t = 0.02
    if n == 3:
        ring = Solid().box([-W / 2, -D / 2, z], [W / 2, hinge_y, z + t])
        ring.cylinder([0, -0.05, z - 0.01], [0, -0.05, z + t + 0.01], W / 2 - 0.07, 24, cut=True)
        part = b.add_part("seat", ring)
        b.revolute(part, [0.0, hinge_y, hinge_z], [0, -1.0, 0], UP, rng.uniform(1.45, 1.6))
        z += t + GAP
    lid = Solid().box([-W / 2, -D / 2, z], [W / 2, hinge_y, z + t])
    part = b.add_part("lid", lid)
    b.revolute(part, [0.0, hinge_y, hinge_z], [0, -1.0, 0], UP, rng.uniform(1.6, 1.75))


def safe(b: ObjectBuilder, n: int) -> None:
    """Safe: thick walls, a heavy door with a dial, optionally an inner drawer (2-3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.35, 0.55), rng.uniform(0.35, 0.5), rng.uniform(0.35, 0.6)
    t = rng.uniform(0.04, 0.06)
    s = Solid()
    if n == 3:
        rows = [0.3 * (H - t), 0.7 * (H - t) - t]
        cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.0, H, rows, [1, 1], t)
        cells = [cells[1], cells[0]]
    else:
        cells = cabinet_body(s, -W / 2, W / 2, -D / 2, D / 2, 0.0, H, [H - t], [1], t)
    b.add_part("base", s)
    if n == 3:
        # The inner drawer sits in the lower compartment, behind its own short front.
        add_drawer(b, cells[1], "drawer", front_t=0.02, travel=0.5)
    c = cells[0]
    fx0, fx1, fz0, fz1 = front_panel_extent(c)
    yf = c.y_front - GAP
    dt = rng.uniform(0.04, 0.06)
    dr = Solid().box([fx0, yf - dt, fz0], [fx1, yf, fz1])
    cx, cz = (fx0 + fx1) / 2, (fz0 + fz1) / 2
    dr.cylinder([cx, yf - dt + 0.001, cz], [cx, yf - dt - 0.025, cz], 0.04, 24)  # dial
    dr.box([fx0 + 0.03, yf - dt - 0.04, cz - 0.06], [fx0 + 0.05, yf - dt + 0.001, cz + 0.06])  # lever
    part = b.add_part("door", dr)
    b.revolute(part, [fx1, yf - dt, fz0], [-1.0, 0, 0], FRONT, rng.uniform(1.4, 1.8))


def suitcase(b: ObjectBuilder, n: int) -> None:
    """Upright suitcase: telescopic handle sliding up, optionally the front shell hinged open (2-3 parts)."""
    rng = b.rng
    W, D, H = rng.uniform(0.38, 0.48), rng.uniform(0.22, 0.3), rng.uniform(0.55, 0.7)
    t = 0.008
    seam = -D / 2 + 0.45 * D
    back = open_box([-W / 2, seam, 0.04], [W / 2, D / 2, H], t, "-y")
    rod_x = 0.12
    tube_y = D / 2 - 0.03
    for sx in (-1, 1):  # handle tubes inside the back shell, open at the top
        back.box([sx * rod_x - 0.012, tube_y - 0.012, 0.2], [sx * rod_x + 0.012, tube_y + 0.012, H])
        back.box([sx * rod_x - 0.008, tube_y - 0.008, 0.25], [sx * rod_x + 0.008, tube_y + 0.008, H + 0.01], cut=True)
        back.cylinder([sx * (W / 2 - 0.05), D / 2 - 0.05, 0.04], [sx * (W / 2 - 0.05), D / 2 - 0.05, 0.0], 0.03, 16)  # wheels
    b.add_part("base", back)
    handle = Solid()
    for sx in (-1, 1):
        handle.box([sx * rod_x - 0.006, tube_y - 0.006, 0.27], [sx * rod_x + 0.006, tube_y + 0.006, H + 0.03])
    handle.box([-rod_x - 0.015, tube_y - 0.015, H + 0.03], [rod_x + 0.015, tube_y + 0.015, H + 0.06])
    part = b.add_part("handle", handle)
    b.prismatic(part, UP, min(rng.uniform(0.3, 0.42), H - 0.35))  # rods stay in their tubes
    if n == 3:
        yf = seam - GAP
        front = open_box([-W / 2, -D / 2, 0.04], [W / 2, yf, H], t, "+y")
        part = b.add_part("front_shell", front)
        b.revolute(part, [-W / 2, yf, 0.0], [1.0, 0, 0], FRONT, rng.uniform(1.4, 1.7))


def bucket(b: ObjectBuilder, n: int) -> None:
    """Bucket: a hollow tapered tub and a hoop handle pivoting on two ears (2 parts)."""
    rng = b.rng
    rb, rt, H = rng.uniform(0.1, 0.13), rng.uniform(0.14, 0.18), rng.uniform(0.22, 0.32)
    t = 0.006
    s = Solid().cylinder([0, 0, 0], [0, 0, H], rb, 40, radius_top=rt)
    s.cylinder([0, 0, t], [0, 0, H + 0.01], rb - t, 40, cut=True, radius_top=rt - t + (rt - rb) * 0.01 / H)
    zp = H - 0.03
    r_at = rb + (rt - rb) * zp / H
    for x0, x1 in ((r_at - 0.012, r_at + 0.004), (-r_at - 0.004, -r_at + 0.012)):
        s.box([x0, -0.015, zp - 0.02], [x1, 0.015, zp + 0.02])  # ears
    b.add_part("base", s)
    R = rt + 0.03
    hoop = Solid()
    k = 12
    pts = [np.array([R * math.cos(a), -R * math.sin(a), zp]) for a in np.linspace(0, math.pi, k + 1)]
    for p0, p1 in zip(pts[:-1], pts[1:]):
        hoop.cylinder(p0 - (p1 - p0) * 0.05, p1 + (p1 - p0) * 0.05, 0.004, 10)
    for sx in (-1, 1):
        hoop.cylinder([sx * (r_at + 0.004 + GAP), 0, zp], [sx * R, 0, zp], 0.004, 10)
    part = b.add_part("handle", hoop)
    b.revolute_axis(part, [0.0, 0.0, zp], [-1.0, 0, 0], rng.uniform(1.5, 1.7))


def stapler(b: ObjectBuilder, n: int) -> None:
    """Stapler: a top arm hinged at the back of the base (2 parts)."""
    rng = b.rng
    L, W = rng.uniform(0.14, 0.2), rng.uniform(0.035, 0.05)
    s = Solid().box([-W / 2, -L / 2, 0.0], [W / 2, L / 2, 0.012])
    s.box([-W / 2, L / 2 - 0.03, 0.012 - 0.001], [W / 2, L / 2, 0.03])  # hinge block
    b.add_part("base", s)
    z0 = 0.03 + GAP
    arm = Solid().box([-W / 2 + 0.002, -L / 2 + 0.005, z0], [W / 2 - 0.002, L / 2, z0 + 0.025])
    part = b.add_part("arm", arm)
    b.revolute(part, [0.0, L / 2, z0], [0, -1.0, 0], UP, rng.uniform(0.9, 1.3))


def scissors(b: ObjectBuilder, n: int) -> None:
    """Scissors: two blades in stacked planes turning about a vertical pivot (2 parts)."""
    rng = b.rng
    L = rng.uniform(0.15, 0.22)
    t = 0.004
    blade_a = Solid().box([-0.012, -0.008, 0.0], [L * 0.55, 0.008, t])
    blade_a.box([-L * 0.45, -0.025, 0.0], [-0.01, 0.0, t])  # finger loop, left
    b.add_part("base", blade_a)
    z = t + GAP
    blade_b = Solid().box([-0.012, -0.008, z], [L * 0.55, 0.008, z + t])
    blade_b.box([-L * 0.45, 0.0, z], [-0.01, 0.025, z + t])
    part = b.add_part("blade", blade_b)
    b.revolute_axis(part, [0.0, 0.0, 0.0], [0, 0, 1.0], rng.uniform(0.6, 0.9))


def usb(b: ObjectBuilder, n: int) -> None:
    """Swivel USB stick: a U-shaped cover turning about a pivot at the stick's back end (2 parts)."""
    rng = b.rng
    L, W, T = rng.uniform(0.045, 0.06), rng.uniform(0.016, 0.02), 0.008
    s = Solid().box([0.0, -W / 2, 0.0], [L, W / 2, T])
    s.box([L - 0.001, -0.006, 0.002], [L + 0.012, 0.006, 0.0065])  # connector
    b.add_part("base", s)
    Lc = math.hypot(L + 0.012, W / 2) + 0.004
    c = Solid()
    for z0, z1 in ((-0.0015 - GAP, -GAP), (T + GAP, T + GAP + 0.0015)):
        c.box([-0.004, -W / 2 - 0.001, z0], [Lc + 0.0015, W / 2 + 0.001, z1])
    c.box([Lc, -W / 2 - 0.001, -0.0015 - GAP], [Lc + 0.0015, W / 2 + 0.001, T + GAP + 0.0015])
    part = b.add_part("cover", c)
    b.revolute_axis(part, [0.002, 0.0, 0.0], [0, 0, 1.0], rng.uniform(2.8, 3.1))


def blade(b: ObjectBuilder, n: int) -> None:
    """Folding knife: a blade turning out of a two-slab handle about a pivot pin (2 parts)."""
    rng = b.rng
    L, h, g, t = rng.uniform(0.09, 0.12), 0.022, 0.0025, 0.004
    s = Solid()
    for y0 in (-g - t, g):
        s.box([0.0, y0, -h / 2], [L, y0 + t, h / 2])
    s.box([L - 0.008, -g - 0.0005, -h / 2], [L, g + 0.0005, h / 2])  # spacer at the far end
    b.add_part("base", s)
    bl = Solid().box([0.004, -g / 2, -h / 2 + 0.003], [L - 0.012, g / 2, h / 2 - 0.003])
    part = b.add_part("blade", bl)
    b.revolute_axis(part, [0.006, 0.0, 0.0], [0, 1.0, 0], rng.uniform(2.9, 3.1))


# ---------------------------------------------------------------------- registry
Generator = Callable[[ObjectBuilder, int], None]

# name -> (generator, allowed part counts, default part count)
CATEGORIES: dict[str, tuple[Generator, tuple[int, ...], int]] = {
    "storage": (storage, tuple(range(2, 21)), 4),
    "table": (table, (2, 3, 4, 5), 3),
    "fridge": (fridge, (2, 3, 4), 3),
    "oven": (oven, (2, 3), 2),
    "washer": (washer, (2, 3), 2),
    "microwave": (microwave, (2,), 2),
    "dishwasher": (dishwasher, (2, 3), 2),
    "laptop": (laptop, (2,), 2),
    "box": (box, (2, 3), 2),
    "door": (door, (2,), 2),
    "window": (window, (2, 3), 2),
    "foldchair": (foldchair, (2,), 2),
    "toilet": (toilet, (2, 3), 3),
    "safe": (safe, (2, 3), 2),
    "suitcase": (suitcase, (2, 3), 2),
    "bucket": (bucket, (2,), 2),
    "stapler": (stapler, (2,), 2),
    "scissors": (scissors, (2,), 2),
    "usb": (usb, (2,), 2),
    "blade": (blade, (2,), 2),
}
