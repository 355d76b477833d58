"""Seeded generators of box-built domestic furniture (tables and shelves, SPEC §3).

Every unit is a set of axis-aligned boxes (boards, legs, panels) in the unit frame:
standing on the floor z = 0, centred in x-y, front towards -y, back towards +y.
Collision geometry is exactly these boxes; the visual mesh is their union.

Each generator also returns its ground truth: the boards that can hold objects
(``Support``: top height and x-y rectangle) so that the mesh-only workspace
extraction (``stages.workspaces``) can be tested against it.

Parameter ranges follow common furniture dimensions (dining tables 0.72–0.78 m,
counter tables up to 1.05 m, coffee tables 0.35–0.5 m, desks 0.72–0.77 m,
bookshelves up to 2.18 m) so that a set of 50 + 50 reproduces the thesis's
statistics (§5.2.2). All draws come from the caller's generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

TABLE_GENERATORS = ("dining_table", "coffee_table", "desk", "sideboard", "nightstand")
SHELF_GENERATORS = ("bookshelf", "cubby", "wall_unit")
# Category mix. Tables: the thesis's median is one workspace per table, so most
# tables are single-surface (dining, single-level coffee tables, closed nightstands).
TABLE_WEIGHTS = (0.46, 0.15, 0.13, 0.16, 0.1)
SHELF_WEIGHTS = (0.55, 0.25, 0.2)
BOARD_MIN_M = 0.018
BOARD_MAX_M = 0.03
MIN_COMPARTMENT_CLEARANCE_M = 0.16
# Parts standing on a board reach this far into it (m): coplanar touching faces make
# the mesh union ambiguous, a small overlap makes it cut the board's top exactly.
OVERLAP_M = 0.001


@dataclass(frozen=True)
class Support:
    """Ground truth of one board top that can hold objects: height (m) and rectangle (m, unit frame)."""

    height: float
    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def area(self) -> float:
        return (self.xmax - self.xmin) * (self.ymax - self.ymin)


@dataclass
class ProceduralUnit:
    """A generated unit: boxes as (B, 3) full sizes and (B, 3) centres (m, unit frame)."""

    generator: str
    category: str
    params: dict[str, float | int | bool | str]
    box_sizes: np.ndarray
    box_centers: np.ndarray
    supports: list[Support]
    wall_behind: bool

    @property
    def height(self) -> float:
        return float((self.box_centers[:, 2] + self.box_sizes[:, 2] / 2).max())


@dataclass
class _Builder:
    lo: list[np.ndarray] = field(default_factory=list)
    hi: list[np.ndarray] = field(default_factory=list)
    supports: list[Support] = field(default_factory=list)

    def box(self, lo, hi, support: bool = False) -> None:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if np.any(hi - lo <= 0):
            raise ValueError(f"degenerate box {lo} {hi}")
        self.lo.append(lo)
        self.hi.append(hi)
        if support:
            self.supports.append(Support(float(hi[2]), float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))

    def unit(self, generator: str, category: str, params: dict, wall_behind: bool) -> ProceduralUnit:
        lo, hi = np.array(self.lo), np.array(self.hi)
        clean = {k: (round(float(v), 6) if isinstance(v, float | np.floating) else v) for k, v in params.items()}
        return ProceduralUnit(generator, category, clean, np.round(hi - lo, 9), np.round((hi + lo) / 2, 9),
                              list(self.supports), wall_behind)


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _legs(b: _Builder, W: float, D: float, z_top: float, s: float, inset: float) -> None:
    """Four square legs of side s from the floor to z_top, inset from the corners."""
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * (W / 2 - inset - s / 2), sy * (D / 2 - inset - s / 2)
            b.box((cx - s / 2, cy - s / 2, 0.0), (cx + s / 2, cy + s / 2, z_top))


def _disk(b: _Builder, radius: float, z0: float, z1: float, n_strips: int, support: bool) -> None:
    """A round board approximated by n_strips axis-aligned strips (an inscribed staircase polygon)."""
    edges = np.linspace(-radius, radius, n_strips + 1)
    for y0, y1 in zip(edges[:-1], edges[1:]):
        half = np.sqrt(max(radius**2 - max(abs(y0), abs(y1)) ** 2, 0.0))
        half = max(half, 0.35 * radius)  # the outermost strips keep a usable width
        b.box((-half, y0, z0), (half, y1, z1))
    if support:
        # Ground truth: the whole disk top is one region (its bounding rectangle is reported).
        b.supports.append(Support(z1, -radius, -radius, radius, radius))


def dining_table(rng: np.random.Generator) -> ProceduralUnit:
    counter = bool(rng.random() < 0.4)
    W, D = _u(rng, 0.9, 2.2), _u(rng, 0.7, 1.1)
    H = _u(rng, 0.88, 1.05) if counter else _u(rng, 0.72, 0.78)
    t, s, inset = _u(rng, 0.025, 0.045), _u(rng, 0.04, 0.08), _u(rng, 0.02, 0.08)
    b = _Builder()
    b.box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H), support=True)
    _legs(b, W, D, H - t, s, inset)
    if rng.random() < 0.6:  # apron rails under the top
        a = _u(rng, 0.06, 0.1)
        x0, y0 = W / 2 - inset - s, D / 2 - inset - s
        for sy in (-1, 1):
            b.box((-x0, sy * y0 - 0.01, H - t - a), (x0, sy * y0 + 0.01, H - t))
    return b.unit("dining_table", "table", dict(width=W, depth=D, height=H, top=t, leg=s, counter=counter), False)


def coffee_table(rng: np.random.Generator) -> ProceduralUnit:
    round_ = bool(rng.random() < 0.4)
    two_levels = bool(rng.random() < 0.45)
    H, t = _u(rng, 0.38, 0.55), _u(rng, 0.02, 0.04)
    low_top = _u(rng, 0.061, 0.15)
    b = _Builder()
    if round_:
        R = _u(rng, 0.3, 0.55)
        _disk(b, R, H - t, H, 8, support=True)
        col = _u(rng, 0.06, 0.12)
        if two_levels:
            r_low = _u(rng, 0.65, 0.85) * R
            _disk(b, r_low, low_top - t, low_top, 6, support=False)
            b.box((-col / 2, -col / 2, low_top - OVERLAP_M), (col / 2, col / 2, H - t))
            # The column stands on the lower disk: that region is an annulus around it.
            b.supports.append(Support(low_top, -r_low, -r_low, r_low, r_low))
        else:
            b.box((-col / 2, -col / 2, 0.0), (col / 2, col / 2, H - t))
            base = _u(rng, 0.25, 0.4)  # two crossing feet, too narrow to hold objects
            b.box((-base / 2, -0.02, 0.0), (base / 2, 0.02, 0.03))
            b.box((-0.02, -base / 2, 0.0), (0.02, base / 2, 0.03))
        params = dict(radius=R, height=H, top=t, two_levels=two_levels, low_top=low_top if two_levels else 0.0)
    else:
        W, D = _u(rng, 0.6, 1.3), _u(rng, 0.4, 0.8)
        s, inset = _u(rng, 0.035, 0.06), _u(rng, 0.0, 0.04)
        b.box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H), support=True)
        _legs(b, W, D, H - t, s, inset)
        if two_levels:
            x0, y0 = W / 2 - inset - s, D / 2 - inset - s
            b.box((-x0, -y0, low_top - t), (x0, y0, low_top), support=True)
        params = dict(width=W, depth=D, height=H, top=t, two_levels=two_levels, low_top=low_top if two_levels else 0.0)
    params["round"] = round_
    return b.unit("coffee_table", "table", params, False)


def _carcass(b: _Builder, x0: float, x1: float, D: float, z0: float, z1: float, t: float,
             n_cols: int, n_shelves: int, back: bool = True, top_support: bool = False) -> None:
    """An open-front cabinet between x0..x1, depth D (y in [-D/2, D/2]), from z0 (floor) to z1.

    Side panels, bottom board on a plinth, top board, ``n_cols`` bays split by
    vertical dividers and ``n_shelves`` evenly spaced internal boards per bay.
    Every bay bottom and internal board is a support; the top is one if asked.
    """
    yb = D / 2 - (0.008 if back else 0.0)
    b.box((x0, -D / 2, z0), (x0 + t, D / 2, z1))
    b.box((x1 - t, -D / 2, z0), (x1, D / 2, z1))
    b.box((x0, -D / 2, z1 - t), (x1, D / 2, z1), support=top_support)
    if back:
        b.box((x0 + t, yb, z0), (x1 - t, D / 2, z1 - t))
    bottom_top = z0 + t
    # One bottom board; the dividers standing on it split its top into one region per bay.
    b.box((x0 + t, -D / 2, z0), (x1 - t, yb, bottom_top))
    inner = np.linspace(x0 + t, x1 - t, n_cols + 1)
    for i in range(n_cols):
        a, c = inner[i] + (t / 2 if i > 0 else 0.0), inner[i + 1] - (t / 2 if i < n_cols - 1 else 0.0)
        b.supports.append(Support(float(bottom_top), float(a), -D / 2, float(c), float(yb)))
        for z in np.linspace(bottom_top, z1 - t, n_shelves + 2)[1:-1]:
            b.box((a, -D / 2 + 0.01, z - t), (c, yb, z), support=True)
    for i in range(1, n_cols):
        # Sunk OVERLAP_M into the boards so that the mesh union cuts the board tops cleanly.
        b.box((inner[i] - t / 2, -D / 2, bottom_top - OVERLAP_M), (inner[i] + t / 2, yb, z1 - t + OVERLAP_M))


def _max_shelves(clear_height: float, t: float, wanted: int) -> int:
    """Largest n <= wanted such that n boards split clear_height into gaps >= the minimum clearance."""
    n = wanted
    while n > 0 and (clear_height - n * t) / (n + 1) < MIN_COMPARTMENT_CLEARANCE_M:
        n -= 1
    return n


def desk(rng: np.random.Generator) -> ProceduralUnit:
    W, D, H = _u(rng, 1.0, 1.8), _u(rng, 0.55, 0.8), _u(rng, 0.72, 0.77)
    t = _u(rng, BOARD_MIN_M, BOARD_MAX_M)
    n_ped = int(rng.integers(1, 3))
    ped_w = _u(rng, 0.35, 0.45)
    plinth = _u(rng, 0.05, 0.1)
    wanted = int(rng.integers(0, 3))
    open_ = bool(rng.random() < 0.4)  # open compartments, else drawer blocks
    b = _Builder()
    b.box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H), support=True)
    sides = (-1, 1) if n_ped == 2 else (1,)
    n_sh = _max_shelves(H - t - plinth - t, t, wanted)
    for sx in sides:
        x0, x1 = (W / 2 - ped_w, W / 2) if sx > 0 else (-W / 2, -W / 2 + ped_w)
        if plinth > 0:
            b.box((x0, -D / 2 + 0.03, 0.0), (x1, D / 2, plinth))
        if open_:
            _carcass_under(b, x0, x1, D, plinth, H - t, t, n_sh)
        else:
            b.box((x0, -D / 2, plinth), (x1, D / 2, H - t))
    if n_ped == 1:
        b.box((-W / 2, -D / 2, 0.0), (-W / 2 + t, D / 2, H - t))  # panel leg
    return b.unit("desk", "table", dict(width=W, depth=D, height=H, board=t, pedestals=n_ped,
                                        pedestal_width=ped_w, shelves=n_sh, plinth=plinth, open=open_), True)


def _carcass_under(b: _Builder, x0: float, x1: float, D: float, z0: float, z1: float, t: float, n_sh: int) -> None:
    """A pedestal below a desk top: sides, back, bottom board and n_sh internal boards; no own top."""
    yb = D / 2 - 0.008
    b.box((x0, -D / 2, z0), (x0 + t, D / 2, z1))
    b.box((x1 - t, -D / 2, z0), (x1, D / 2, z1))
    b.box((x0 + t, yb, z0), (x1 - t, D / 2, z1))
    b.box((x0 + t, -D / 2, z0), (x1 - t, yb, z0 + t), support=True)
    for z in np.linspace(z0 + t, z1, n_sh + 2)[1:-1]:
        b.box((x0 + t, -D / 2 + 0.01, z - t), (x1 - t, yb, z), support=True)


def sideboard(rng: np.random.Generator) -> ProceduralUnit:
    W, D, H = _u(rng, 1.0, 2.2), _u(rng, 0.35, 0.5), _u(rng, 0.6, 1.0)
    t = _u(rng, BOARD_MIN_M, BOARD_MAX_M)
    plinth = _u(rng, 0.05, 0.12)
    closed = bool(rng.random() < 0.5)  # doors/drawers: a closed body
    n_cols = int(rng.integers(1, 4))
    n_sh = _max_shelves(H - plinth - 2 * t, t, int(rng.integers(0, 2)))
    b = _Builder()
    b.box((-W / 2, -D / 2 + 0.03, 0.0), (W / 2, D / 2, plinth))
    if closed:
        b.box((-W / 2, -D / 2, plinth), (W / 2, D / 2, H), support=True)
    else:
        _carcass(b, -W / 2, W / 2, D, plinth, H, t, n_cols, n_sh, top_support=True)
    return b.unit("sideboard", "table", dict(width=W, depth=D, height=H, board=t, plinth=plinth, closed=closed,
                                             columns=n_cols, shelves=n_sh), True)


def nightstand(rng: np.random.Generator) -> ProceduralUnit:
    W, D, H = _u(rng, 0.35, 0.6), _u(rng, 0.3, 0.45), _u(rng, 0.45, 0.7)
    t = _u(rng, BOARD_MIN_M, BOARD_MAX_M)
    niche = bool(rng.random() < 0.4)
    b = _Builder()
    b.box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H), support=True)
    if niche:
        # Open niche at the bottom, a closed drawer block above it.
        drawer = _u(rng, 0.15, 0.22)
        b.box((-W / 2, -D / 2, 0.0), (-W / 2 + t, D / 2, H - t))
        b.box((W / 2 - t, -D / 2, 0.0), (W / 2, D / 2, H - t))
        b.box((-W / 2 + t, D / 2 - 0.008, 0.0), (W / 2 - t, D / 2, H - t))
        b.box((-W / 2 + t, -D / 2, H - t - drawer), (W / 2 - t, D / 2 - 0.008, H - t))
        low = _u(rng, 0.07, 0.12)
        b.box((-W / 2 + t, -D / 2, low - t), (W / 2 - t, D / 2 - 0.008, low), support=True)
    else:
        b.box((-W / 2, -D / 2, 0.0), (W / 2, D / 2, H - t))  # a closed body with drawers
    return b.unit("nightstand", "table", dict(width=W, depth=D, height=H, board=t, niche=niche), False)


def bookshelf(rng: np.random.Generator) -> ProceduralUnit:
    bays = int(rng.choice([1, 1, 1, 1, 1, 2, 2, 3]))
    W = bays * _u(rng, 0.4, 0.9)
    D, H = _u(rng, 0.25, 0.4), _u(rng, 1.0, 2.18)
    t = _u(rng, BOARD_MIN_M, BOARD_MAX_M)
    plinth = _u(rng, 0.0, 0.08)
    n_boards = int(rng.integers(2, 9))  # bottom + top + internal boards
    # Half of the bookcases stand on a closed cupboard base (doors): open boards above it only.
    base = _u(rng, 0.6, 0.9) if (rng.random() < 0.5 and H > 1.5) else 0.0
    z0 = max(plinth, base)
    n_sh = _max_shelves(H - z0 - 2 * t, t, n_boards - 2)
    b = _Builder()
    if base > 0:
        b.box((-W / 2, -D / 2, 0.0), (W / 2, D / 2, base))
    elif plinth > 0:
        b.box((-W / 2 + t, -D / 2 + 0.02, 0.0), (W / 2 - t, D / 2, plinth))
    _carcass(b, -W / 2, W / 2, D, z0, H, t, bays, n_sh, top_support=True)
    return b.unit("bookshelf", "shelf", dict(width=W, depth=D, height=H, board=t, plinth=plinth,
                                             bays=bays, boards=n_sh + 2, base=base), True)


def _grid(rng: np.random.Generator, name: str, cols: tuple[int, int], rows: tuple[int, int],
          cell_w: tuple[float, float], cell_h: tuple[float, float], depth: tuple[float, float],
          base_probability: float) -> ProceduralUnit:
    t = _u(rng, BOARD_MIN_M, BOARD_MAX_M)
    c = int(rng.integers(cols[0], cols[1] + 1))
    r = int(rng.integers(rows[0], rows[1] + 1))
    cw, ch = _u(rng, *cell_w), _u(rng, *cell_h)
    plinth = _u(rng, 0.0, 0.08)
    if rng.random() < base_probability:  # a closed cupboard base under the grid
        plinth = _u(rng, 0.4, 0.8)
    r = min(r, int((2.18 - plinth - t) // (ch + t)))  # stay below 2.18 m
    r = max(r, 1)
    while r * c > 19:
        r -= 1
    W, D = c * (cw + t) + t, _u(rng, *depth)
    H = plinth + r * (ch + t) + t
    b = _Builder()
    if plinth > 0:
        b.box((-W / 2 + t, -D / 2 + (0.02 if plinth < 0.1 else 0.0), 0.0), (W / 2 - t, D / 2, plinth))
    _carcass(b, -W / 2, W / 2, D, plinth, H, t, c, r - 1, top_support=True)
    return b.unit(name, "shelf", dict(width=W, depth=D, height=H, board=t, plinth=plinth, columns=c, rows=r), True)


def cubby(rng: np.random.Generator) -> ProceduralUnit:
    return _grid(rng, "cubby", (2, 3), (2, 4), (0.3, 0.4), (0.3, 0.4), (0.3, 0.42), 0.5)


def wall_unit(rng: np.random.Generator) -> ProceduralUnit:
    """A large cupboard/wall unit (2.3–3.2 m wide): the largest look-to volumes of the set."""
    return _grid(rng, "wall_unit", (3, 4), (4, 5), (0.65, 0.85), (0.4, 0.5), (0.5, 0.7), 0.0)


GENERATORS = {f.__name__: f for f in (dining_table, coffee_table, desk, sideboard, nightstand,
                                       bookshelf, cubby, wall_unit)}


def generate_unit(category: str, rng: np.random.Generator) -> ProceduralUnit:
    """Draw a generator of ``category`` ('table' | 'shelf') by the category mix, then its parameters."""
    names, weights = (TABLE_GENERATORS, TABLE_WEIGHTS) if category == "table" else (SHELF_GENERATORS, SHELF_WEIGHTS)
    name = names[int(rng.choice(len(names), p=np.asarray(weights) / np.sum(weights)))]
    return GENERATORS[name](rng)


def boxes_mesh(box_sizes: np.ndarray, box_centers: np.ndarray) -> trimesh.Trimesh:
    """Union of axis-aligned boxes ((B, 3) sizes, (B, 3) centres, m) as one watertight mesh.

    The union (manifold3d) removes hidden faces such as a leg top under a table top,
    so that only visible upward faces reach the workspace extraction.
    """
    parts = [trimesh.creation.box(extents=s, transform=trimesh.transformations.translation_matrix(c))
             for s, c in zip(box_sizes, box_centers)]
    if len(parts) == 1:
        return parts[0]
    mesh = trimesh.boolean.union(parts, engine="manifold")
    mesh.merge_vertices()
    return mesh
