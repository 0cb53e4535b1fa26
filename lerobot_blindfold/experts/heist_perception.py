"""What a heist operator can tell from the (blindfolded) 64x64 frame: walls, locks, keys, the gem, itself.

:class:`HeistPerception` knows the game's art the way a person who has played it does: the dirt wall tile, the
three locks, the three keys, the gem and the nine backgrounds, rendered with the same Qt-exact primitives
(:mod:`lerobot_blindfold.procgen.qtblit`) and geometry that draw the frame. It never sees the level state:
:meth:`HeistPerception.look` classifies only the pixels inside the lit disc.

- **Walls** land on fixed pixels: a cell is a wall when enough of the pixels only its tile covers are visible
  and all equal the tile's; an open cell shows background (or an entity) there instead.
- **Locks** sit exactly on their cell (``rx = ry = 0.5``), so each theme's lock is a fixed template per cell.
- **Keys and the gem** sit at float positions inside their cells, so they are found by colour: each one's
  opaque sprite colours minus any colour another sprite or the wall shares (the backgrounds share none of
  them; pixels equal to some background at that spot are ignored anyway). A pixel's cell is its key's cell,
  since the sprite lies inside the cell.
- The agent's own sprite (it rotates) is masked out, and so is the held-key display at the top right for
  the keys the expert remembers holding. When the whole display slot of a key is in view and shows it, that
  key is held; otherwise held keys are the expert's own memory of pickups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lerobot_blindfold.procgen import qtblit
from lerobot_blindfold.procgen.assets import load_rgba
from lerobot_blindfold.procgen.heist_blit import draw_rotated, fill
from lerobot_blindfold.procgen.heist_gen import (
    AGENT_R, EXIT, KEY, KEY_ASPECT, LOCKED_DOOR, MAX_KEYS, NUM_BACKGROUNDS, RING_KEY_R, WORLD_DIM,
)
from lerobot_blindfold.procgen.heist_render import qt_rotation

WALL_OBJ = 51  # Procgen's WALL grid code, for color_for_type
GEM = MAX_KEYS  # the class index of the gem among the colour classes 0..2 (keys by theme) and 3
MIN_CELL_PIXELS = 4  # visible pixels needed to call a cell wall, open or locked
MIN_ITEM_PIXELS = 2  # signature pixels needed to believe in a key or the gem
AGENT_MASK_PX = 0.5  # margin around the agent sprite's rotated extent


@dataclass
class Sight:
    """One frame's reading: cell kinds (``"wall"``, ``"open"``, ``("lock", theme)``), items and the agent."""

    cells: dict[tuple[int, int], object] = field(default_factory=dict)
    keys: dict[int, tuple[int, int]] = field(default_factory=dict)  # theme -> cell of a key lying there
    gem: tuple[int, int] | None = None
    agent: tuple[float, float] = (0.0, 0.0)  # world (x, y), y up
    pixels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # flat indices it could read
    pixel_item: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # item class there, or -1
    ring: set[int] = field(default_factory=set)  # keys the display shows as held (when the disc covers it)

    @property
    def agent_cell(self) -> tuple[int, int]:
        return int(math.floor(self.agent[0])), int(math.floor(self.agent[1]))


def _rgb_codes(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.int64)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def _opaque_codes(name: str) -> set[int]:
    sprite = qtblit.premultiplied_sprite(name)
    return set(_rgb_codes(sprite[sprite[..., 3] == 255][:, :3]).tolist())


class HeistPerception:
    """Reads heist frames of one world size and asset style (``distribution_mode`` picks the size)."""

    def __init__(
        self, distribution_mode: str = "easy", use_backgrounds: bool = True, use_monochrome_assets: bool = False,
        size: int = 64,
    ) -> None:
        if distribution_mode not in WORLD_DIM:
            raise ValueError(f"unknown distribution_mode {distribution_mode!r}; valid: {sorted(WORLD_DIM)}")
        self.w = w = WORLD_DIM[distribution_mode]
        self.size = size
        self.mono = bool(use_monochrome_assets)
        self.geom = g = qtblit.Geometry.make(w, size)
        n_pix = size * size
        ys, xs = np.mgrid[0:size, 0:size]
        self._pix_rc = np.stack([ys.ravel() + 0.5, xs.ravel() + 0.5], axis=1)
        # The backgrounds the frame may show under everything (black without backgrounds).
        self.backgrounds = self._backgrounds(use_backgrounds).reshape(-1, n_pix, 3)
        bg_codes = _rgb_codes(self.backgrounds)  # (B, P)
        self._build_walls(bg_codes)
        self._build_locks(bg_codes)
        self._build_item_colours()
        self._build_key_display()
        self.agent_mask_px = float(AGENT_R * g.unit) * math.sqrt(2.0) + AGENT_MASK_PX  # any facing
        self.cell_of_pixel = self._cells_of(self._pix_rc)
        self._cell_area = np.bincount(self.cell_of_pixel[self.cell_of_pixel >= 0], minlength=w * w)

    # -- construction ------------------------------------------------------------------------------------
    def _build_walls(self, bg_codes: np.ndarray) -> None:
        """Per pixel, the one wall tile that covers it (-1 where tiles overlap, or a background could match)."""
        w, n_pix = self.w, self.size * self.size
        cover = np.zeros(n_pix, np.int64)
        owner = np.full(n_pix, -1, np.int64)
        wall_ref = np.zeros((n_pix, 3), np.uint8)
        tile = qtblit.premultiplied_sprite("heist_wall")
        for x in range(w):
            for y in range(w):
                idx, rgb, _ = self._blit(self.geom.tile_rect(x, y), tile, qtblit.color_for_type(WALL_OBJ))
                cover[idx] += 1
                owner[idx] = y * w + x
                wall_ref[idx] = rgb
        owner[cover != 1] = -1
        owner[(bg_codes == _rgb_codes(wall_ref)[None, :]).any(axis=0)] = -1
        self.wall_owner, self.wall_ref = owner, wall_ref

    def _build_locks(self, bg_codes: np.ndarray) -> None:
        """A fixed template per cell and theme: the opaque pixels of a lock drawn on that cell."""
        w, n_pix = self.w, self.size * self.size
        self.lock_cell = np.full(n_pix, -1, np.int64)  # each pixel lies in one cell's lock rectangle
        self.lock_ref = np.zeros((MAX_KEYS, n_pix, 3), np.uint8)
        self.lock_opaque = np.zeros((MAX_KEYS, n_pix), bool)
        for k in range(MAX_KEYS):
            sprite = qtblit.premultiplied_sprite(f"lock_{k}")
            for x in range(w):
                for y in range(w):
                    rect = self.geom.entity_rect(x + 0.5, y + 0.5, 0.5, 0.5)
                    idx, rgb, opaque = self._blit(rect, sprite, qtblit.color_for_type(LOCKED_DOOR, k))
                    self.lock_cell[idx] = y * w + x
                    self.lock_ref[k, idx] = rgb
                    self.lock_opaque[k, idx] = opaque
            self.lock_opaque[k] &= ~(bg_codes == _rgb_codes(self.lock_ref[k])[None, :]).any(axis=0)

    def _build_item_colours(self) -> None:
        """Colours only one key (or the gem) shows: not the other keys, the gem, the wall, the agent, nor
        another theme's lock. (A key shares most colours with its own lock, which its template tells apart.)"""
        if self.mono:
            def flat(t: int, k: int = 0) -> set[int]:
                return {int(_rgb_codes(np.array(qtblit.color_for_type(t, k))))}
            items = [flat(KEY, k) for k in range(MAX_KEYS)] + [flat(EXIT)]
            locks = [flat(LOCKED_DOOR, k) for k in range(MAX_KEYS)]
            scenery = flat(WALL_OBJ) | flat(0)
        else:
            items = [_opaque_codes(f"key_{k}") for k in range(MAX_KEYS)] + [_opaque_codes("gem")]
            locks = [_opaque_codes(f"lock_{k}") for k in range(MAX_KEYS)]
            scenery = _opaque_codes("heist_wall") | _opaque_codes("heist_agent")
        codes, classes = [], []
        for c, mine in enumerate(items):
            shared = scenery.union(*(o for j, o in enumerate(items) if j != c))
            shared = shared.union(*(o for j, o in enumerate(locks) if j != c))
            for code in sorted(mine - shared):
                codes.append(code)
                classes.append(c)
        order = np.argsort(codes)
        self.sig_codes = np.asarray(codes, np.int64)[order]
        self.sig_class = np.asarray(classes, np.int64)[order]
        if not all((self.sig_class == c).any() for c in range(GEM + 1)):
            raise RuntimeError("the key and gem sprites share all their colours; cannot tell them apart")

    def _build_key_display(self) -> None:
        """Slot k of the display shows key k once held (rotated by 90 degrees, absolute coordinates): its
        footprint and opaque pixels, from drawing it over black and over white (opaque pixels agree)."""
        size, n_pix = self.size, self.size * self.size
        self.ring_masks = np.zeros((MAX_KEYS, n_pix), bool)
        self.ring_opaque = np.zeros((MAX_KEYS, n_pix), bool)
        self.ring_ref = np.zeros((MAX_KEYS, n_pix, 3), np.uint8)
        sina, cosa = qt_rotation(float(np.float32(np.float32(math.pi) / np.float32(2))))
        rx, ry = float(RING_KEY_R), np.float32(RING_KEY_R / KEY_ASPECT)
        for k in range(MAX_KEYS):
            rect = self.geom.abs_rect(np.float32(1 - rx * (2 * k + 1.25)), np.float32(rx * 0.75), RING_KEY_R, ry)
            over = [np.full((size, size, 3), v, np.uint8) for v in (0, 255)]
            for canvas in over:
                if self.mono:
                    fill(canvas, *rect, np.asarray(qtblit.color_for_type(KEY, k), np.int64))
                else:
                    draw_rotated(canvas, qtblit.premultiplied_sprite(f"key_{k}").astype(np.int64), *rect, sina, cosa)
            black, white = (c.reshape(-1, 3) for c in over)
            self.ring_masks[k] = (black != 0).any(axis=1) | (white != 255).any(axis=1)
            self.ring_opaque[k] = (black == white).all(axis=1)
            self.ring_ref[k] = black

    def _blit(self, rect, sprite: np.ndarray, flat: tuple[int, int, int]):
        """Flat pixel indices a blit (or, in monochrome, a fill) covers, its colours there, which are opaque."""
        size = self.size
        if self.mono:
            x0, x1 = qtblit.fill_span(rect[0], rect[2], size)
            y0, y1 = qtblit.fill_span(rect[1], rect[3], size)
            idx = (np.arange(y0, y1)[:, None] * size + np.arange(x0, x1)[None, :]).ravel()
            rgb = np.broadcast_to(np.asarray(flat, np.uint8), (idx.size, 3))
            opaque = np.ones(idx.size, bool)
        else:
            ty1, tx1, rows, cols = qtblit.blit_indices(rect, sprite.shape, (size, size, 3))
            idx = ((ty1 + np.arange(rows.size))[:, None] * size + (tx1 + np.arange(cols.size))[None, :]).ravel()
            patch = sprite[rows[:, None], cols[None, :]].reshape(-1, 4)
            rgb, opaque = patch[:, :3], patch[:, 3] == 255
        return idx, rgb, opaque

    def _backgrounds(self, use_backgrounds: bool) -> np.ndarray:
        canvases = np.zeros((NUM_BACKGROUNDS if use_backgrounds else 1, self.size, self.size, 3), np.uint8)
        if use_backgrounds:
            for i in range(NUM_BACKGROUNDS):
                qtblit.scale_blit(canvases[i], load_rgba(f"background_{i}"), self.geom.background_rect(), opaque=True)
        return canvases

    def _cells_of(self, rc: np.ndarray) -> np.ndarray:
        """Cell index ``y * w + x`` of points given as (row, col) pixel coordinates (-1 off the world)."""
        g = self.geom
        x = np.floor((rc[:, 1] + float(g.x_off)) / float(g.unit)).astype(np.int64)
        y = np.floor(float(g.view_dim) - (rc[:, 0] - float(g.y_off)) / float(g.unit)).astype(np.int64)
        ok = (x >= 0) & (x < self.w) & (y >= 0) & (y < self.w)
        return np.where(ok, y * self.w + x, -1)

    def complete_cells(self, seen: np.ndarray) -> np.ndarray:
        """bool (w, w) [y, x]: cells all of whose pixels are among ``seen`` (bool per flat pixel)."""
        got = np.bincount(self.cell_of_pixel[seen & (self.cell_of_pixel >= 0)], minlength=self.w * self.w)
        return (got == self._cell_area).reshape(self.w, self.w)

    # -- reading a frame -------------------------------------------------------------------------------
    def agent_position(self, center_frac) -> tuple[float, float]:
        """World (x, y) of the agent whose sprite is centred at ``center_frac`` (row, col fractions)."""
        g = self.geom
        row, col = float(center_frac[0]) * self.size, float(center_frac[1]) * self.size
        return (col + float(g.x_off)) / float(g.unit), float(g.view_dim) - (row - float(g.y_off)) / float(g.unit)

    def look(self, frame: np.ndarray, center_frac, radius_frac: float | None, held=(),
             lit: np.ndarray | None = None) -> Sight:
        """Read every cell and item the visible pixels settle (``radius_frac=None``: the whole frame).

        ``held``: the themes of the keys the agent holds (its own memory), whose display slots to ignore.
        ``lit``: where a blindfold says which pixels it left lit (the view's ``view_lit``), only those are seen.
        """
        w, n_cells = self.w, self.w * self.w
        flat = np.asarray(frame).reshape(-1, 3)
        centre = np.array([float(center_frac[0]) * self.size, float(center_frac[1]) * self.size])
        d2 = np.square(self._pix_rc - centre).sum(axis=1)
        visible = d2 > self.agent_mask_px ** 2
        if radius_frac is not None:
            # One pixel of margin: the blindfold tests pixel corners, this tests pixel centres.
            r = float(radius_frac) * self.size - 1.0
            visible &= d2 <= r * r
        if lit is not None:
            visible &= np.asarray(lit, bool).reshape(-1)
        # The key display: a slot whose visible opaque pixels all show its key is a held key; its pixels (and
        # those of held keys' slots) are not the scene's.
        ring = set()
        for k in range(MAX_KEYS):
            at = np.flatnonzero(visible & self.ring_opaque[k])
            consistent = bool((flat[at] == self.ring_ref[k, at]).all())
            if consistent and at.size == self.ring_opaque[k].sum():  # the whole slot in view
                ring.add(k)
            if k in held or (consistent and at.size > 0):
                visible &= ~self.ring_masks[k]
        vis = np.flatnonzero(visible)
        seen = flat[vis]
        sight = Sight(agent=self.agent_position(center_frac), ring=ring)

        # Walls and open cells from the pixels one tile owns.
        own = self.wall_owner[vis]
        m = own >= 0
        is_wall = (seen[m] == self.wall_ref[vis[m]]).all(axis=1)
        n_seen = np.bincount(own[m], minlength=n_cells)
        n_wall = np.bincount(own[m], weights=is_wall, minlength=n_cells)
        # Locks from the fixed templates.
        lc = self.lock_cell[vis]
        lock_theme = np.full(n_cells, -1, np.int64)
        lock_possible = np.zeros(n_cells, bool)
        for k in range(MAX_KEYS):
            mk = (lc >= 0) & self.lock_opaque[k, vis]
            same = (seen[mk] == self.lock_ref[k, vis[mk]]).all(axis=1)
            n_t = np.bincount(lc[mk], minlength=n_cells)
            n_same = np.bincount(lc[mk], weights=same, minlength=n_cells)
            consistent = n_same == n_t
            lock_possible |= consistent & (n_t > 0)
            lock_theme[(n_t >= MIN_CELL_PIXELS) & consistent] = k
        for c in np.flatnonzero((n_seen >= MIN_CELL_PIXELS) | (lock_theme >= 0)).tolist():
            xy = (c % w, c // w)
            if lock_theme[c] >= 0:
                sight.cells[xy] = ("lock", int(lock_theme[c]))
            elif n_wall[c] == n_seen[c]:
                sight.cells[xy] = "wall"
            elif not lock_possible[c]:
                sight.cells[xy] = "open"
        me = sight.agent_cell
        if 0 <= me[0] < w and 0 <= me[1] < w:
            sight.cells[me] = "open"  # it stands there (its sprite hides the cell)

        # Keys and the gem from signature colours that no background shows at that pixel.
        pos = np.searchsorted(self.sig_codes, _rgb_codes(seen))
        pos = np.minimum(pos, self.sig_codes.size - 1)
        hit = self.sig_codes[pos] == _rgb_codes(seen)
        hit &= ~(self.backgrounds[:, vis] == seen[None]).all(axis=2).any(axis=0)
        hit &= self.cell_of_pixel[vis] >= 0
        sight.pixels = vis
        sight.pixel_item = np.where(hit, self.sig_class[pos], -1)
        # Items count only in cells read as open (a lock, even a partly seen one, shares its key's colours).
        not_open = {(c % w, c // w) for c in range(n_cells) if sight.cells.get((c % w, c // w)) != "open"}
        sight.keys, sight.gem = self.items(vis, sight.pixel_item, not_open)
        return sight

    def items(self, pixels: np.ndarray, pixel_item: np.ndarray, not_open: set[tuple[int, int]]
              ) -> tuple[dict[int, tuple[int, int]], tuple[int, int] | None]:
        """Keys (theme -> cell) and the gem's cell from item classes read at ``pixels`` (one frame, or a memory
        of many): a cell holds an item when ``MIN_ITEM_PIXELS`` of its pixels show that item's colours.

        ``not_open``: cells to ignore, which must include every cell not known to be open (a door's lock
        shows its key's colours).
        """
        w = self.w
        m = pixel_item >= 0
        keys: dict[int, tuple[int, int]] = {}
        gem = None
        if not m.any():
            return keys, gem
        votes = np.zeros((GEM + 1, w * w), np.int64)
        np.add.at(votes, (pixel_item[m], self.cell_of_pixel[pixels[m]]), 1)
        for cls, c in zip(*np.nonzero(votes >= MIN_ITEM_PIXELS), strict=True):
            xy = (int(c) % w, int(c) // w)
            if xy in not_open:
                continue  # items lie only in open cells
            if cls == GEM:
                gem = xy
            else:
                keys[int(cls)] = xy
        return keys, gem
