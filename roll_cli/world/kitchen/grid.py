"""Occupancy grid with the robot radius inflated, and an A* planner on it (numpy, no pybullet)."""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

import numpy as np

from roll_cli.world.kitchen.layout import Layout

_SQRT2 = math.sqrt(2.0)
_NEIGHBOURS = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
               (1, 1, _SQRT2), (1, -1, _SQRT2), (-1, 1, _SQRT2), (-1, -1, _SQRT2))


class OccupancyGrid:
    """The room's floor as cells of ``res`` metres, each with its clearance (distance to the
    nearest wall or furniture).

    Args:
        layout: The world layout.
        inflate: Radius (robot radius plus safety clearance) a cell needs to be free.
    """

    def __init__(self, layout: Layout, inflate: float) -> None:
        from scipy.ndimage import distance_transform_edt

        self.res = res = layout.physics.grid_resolution
        self.width, self.depth = layout.room.width, layout.room.depth
        self.nx = int(math.ceil(self.width / res))
        self.ny = int(math.ceil(self.depth / res))
        self.inflate = inflate
        xs = (np.arange(self.nx) + 0.5) * res
        ys = (np.arange(self.ny) + 0.5) * res
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        occ = np.zeros((self.nx + 2, self.ny + 2), dtype=bool)
        occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True  # the walls around the room
        inner = occ[1:-1, 1:-1]
        for f in layout.furniture:
            dx, dy = gx - f.pose.x, gy - f.pose.y
            if f.shape == "cylinder":
                inner |= np.hypot(dx, dy) <= f.size[0] / 2
            else:
                c, s = math.cos(-f.pose.yaw), math.sin(-f.pose.yaw)
                lx, ly = c * dx - s * dy, s * dx + c * dy
                inner |= (np.abs(lx) <= f.size[0] / 2) & (np.abs(ly) <= f.size[1] / 2)
        # distance in metres from a cell centre to the nearest obstacle's edge (approx.)
        dist = distance_transform_edt(~occ)[1:-1, 1:-1] * res - res / 2
        self.clearance: np.ndarray = np.maximum(dist, 0.0)
        self.static_free: np.ndarray = self.clearance >= inflate
        # step cost multiplier: passing close to obstacles costs more (keeps paths central)
        pref = inflate + 0.3
        self._mult: list[float] = (1.0 + 2.0 * np.maximum(pref - self.clearance, 0.0)).ravel().tolist()

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """The cell containing (x, y), clamped into the grid."""
        i = min(max(int(x / self.res), 0), self.nx - 1)
        j = min(max(int(y / self.res), 0), self.ny - 1)
        return i, j

    def center(self, i: int, j: int) -> tuple[float, float]:
        """The centre of cell (i, j)."""
        return (i + 0.5) * self.res, (j + 0.5) * self.res

    def is_free(self, x: float, y: float, free: np.ndarray | None = None) -> bool:
        """Whether the robot fits at (x, y)."""
        if not (0.0 <= x < self.width and 0.0 <= y < self.depth):
            return False
        i, j = self.cell(x, y)
        return bool((self.static_free if free is None else free)[i, j])

    def with_discs(self, discs: Sequence[tuple[float, float, float]]) -> np.ndarray:
        """The free mask with discs (x, y, radius: already including the robot's) blocked."""
        free = self.static_free.copy()
        if not discs:
            return free
        xs = (np.arange(self.nx) + 0.5) * self.res
        ys = (np.arange(self.ny) + 0.5) * self.res
        for cx, cy, r in discs:
            i0, i1 = max(int((cx - r) / self.res), 0), min(int((cx + r) / self.res) + 1, self.nx)
            j0, j1 = max(int((cy - r) / self.res), 0), min(int((cy + r) / self.res) + 1, self.ny)
            if i0 >= i1 or j0 >= j1:
                continue
            gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
            free[i0:i1, j0:j1] &= np.hypot(gx - cx, gy - cy) > r
        return free

    def nearest_free(self, x: float, y: float, free: np.ndarray, max_r: float = 0.5) -> tuple[int, int] | None:
        """The free cell nearest to (x, y) within ``max_r`` metres."""
        ci, cj = self.cell(x, y)
        if free[ci, cj]:
            return ci, cj
        k = int(max_r / self.res) + 1
        i0, i1 = max(ci - k, 0), min(ci + k + 1, self.nx)
        j0, j1 = max(cj - k, 0), min(cj + k + 1, self.ny)
        sub = free[i0:i1, j0:j1]
        idx = np.argwhere(sub)
        if idx.size == 0:
            return None
        d = (idx[:, 0] + i0 - ci) ** 2 + (idx[:, 1] + j0 - cj) ** 2
        bi, bj = idx[int(np.argmin(d))]
        if math.sqrt(float(d.min())) * self.res > max_r:
            return None
        return int(bi + i0), int(bj + j0)

    def line_free(self, a: tuple[float, float], b: tuple[float, float], free: np.ndarray) -> bool:
        """Whether the straight segment a-b stays in free cells."""
        d = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(int(d / (self.res * 0.5)), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        ii = np.clip(((a[0] + (b[0] - a[0]) * t) / self.res).astype(int), 0, self.nx - 1)
        jj = np.clip(((a[1] + (b[1] - a[1]) * t) / self.res).astype(int), 0, self.ny - 1)
        return bool(free[ii, jj].all())

    def plan(self, start: tuple[float, float], goal: tuple[float, float],
             free: np.ndarray | None = None) -> list[tuple[float, float]] | None:
        """A* from start to goal on the free mask (8-connected, with a cost for passing
        close to obstacles), shortened by line-of-sight smoothing.

        Returns:
            The path as (x, y) way points from start to goal, or None if there is none.
        """
        free = self.static_free if free is None else free
        s = self.nearest_free(start[0], start[1], free)
        g = self.cell(*goal)
        if s is None or not free[g]:
            return None
        nx, ny = self.nx, self.ny
        freel = free.ravel().tolist()
        mult = self._mult
        gi, gj = g
        start_id, goal_id = s[0] * ny + s[1], gi * ny + gj
        n = nx * ny
        gcost = [math.inf] * n
        gcost[start_id] = 0.0
        parent = [-2] * n
        parent[start_id] = -1
        closed = bytearray(n)
        openq: list[tuple[float, int]] = [(0.0, start_id)]
        sq = math.sqrt
        push, pop = heapq.heappush, heapq.heappop
        offs = [(di * ny + dj, di, dj, st) for di, dj, st in _NEIGHBOURS]
        while openq:
            _, cur = pop(openq)
            if cur == goal_id:
                break
            if closed[cur]:
                continue
            closed[cur] = 1
            ci, cj = divmod(cur, ny)
            gc = gcost[cur]
            for off, di, dj, step in offs:
                ni, nj = ci + di, cj + dj
                if ni < 0 or nj < 0 or ni >= nx or nj >= ny:
                    continue
                nid = cur + off
                if closed[nid] or not freel[nid]:
                    continue
                ng = gc + step * mult[nid]
                if ng < gcost[nid]:
                    gcost[nid] = ng
                    parent[nid] = cur
                    ddi, ddj = ni - gi, nj - gj
                    push(openq, (ng + sq(ddi * ddi + ddj * ddj), nid))
        if parent[goal_id] == -2:
            return None
        cells = []
        cur = goal_id
        while cur != -1:
            cells.append(divmod(cur, ny))
            cur = parent[cur]
        cells.reverse()
        pts = [start] + [self.center(i, j) for i, j in cells[1:-1]] + [goal]
        return self._smooth(pts, free)

    def _smooth(self, pts: list[tuple[float, float]], free: np.ndarray) -> list[tuple[float, float]]:
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.line_free(pts[i], pts[j], free):
                j -= 1
            out.append(pts[j])
            i = j
        return out
