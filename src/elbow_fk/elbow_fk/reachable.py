"""The piston lengths the mechanism can produce: the reachable set in (l1, l2).

The inverse kinematics maps the workspace rectangle (theta, phi) one-to-one onto a curved
region of (l1, l2) (``kinematics.check_workspace`` proves it for the geometry); its
boundary is the image of the rectangle's four sides. ``ReachableSet`` samples that
boundary into a polygon once, at start, and then answers "is (l1, l2) within ``margin`` of
the region?" in about a microsecond: a cell map over the bounding box says inside or
outside at once for every cell the boundary does not come near; in the thin band of cells
along the boundary the answer is exact, from the few polygon edges in that cell.

Numpy builds the map; a query is plain float arithmetic (numpy on two scalars would cost
several microseconds, and fk_node asks at 1 kHz). No ROS import.
"""

from __future__ import annotations

import math

import numpy as np

from elbow_fk import kinematics

#: polygon edges are at most this long [m]: the chord of the boundary curve (radius of
#: curvature >= ~10 mm here) then lies within 0.5 um of it, far below any margin used
MAX_EDGE_M = 2.0e-4
#: side of the cells of the map [m]: boundary cells hold ~2 edges each
CELL_M = 1.0e-4

_IN, _OUT, _BOUNDARY = 1, 0, 2


def boundary_poses(geom: kinematics.Geometry, widen_rad: float = 0.0,
                   max_edge_m: float = MAX_EDGE_M) -> np.ndarray:
    """Poses (N, 2) around the workspace rectangle widened by ``widen_rad`` on every side,
    in order, closed implicitly (the last connects to the first); spaced so that their IK
    images are at most ``max_edge_m`` apart (the IK moves at most |J| m per radian)."""
    (t0, t1), (p0, p1) = geom.theta_limits, geom.phi_limits
    t0, t1, p0, p1 = t0 - widen_rad, t1 + widen_rad, p0 - widen_rad, p1 + widen_rad
    corners = [(t0, p0), (t1, p0), (t1, p1), (t0, p1)]
    coarse = kinematics.workspace_grid(geom, math.radians(1.0))
    speed = float(np.max(np.abs(kinematics.jacobian(geom, coarse[:, 0], coarse[:, 1]))))
    step = 0.5 * max_edge_m / (speed * math.sqrt(2.0))  # rad; half: the grid misses peaks
    sides = []
    for (ta, pa), (tb, pb) in zip(corners, corners[1:] + corners[:1]):
        n = max(2, int(math.ceil(max(abs(tb - ta), abs(pb - pa)) / step)))
        s = np.arange(n) / n
        sides.append(np.stack([ta + (tb - ta) * s, pa + (pb - pa) * s], -1))
    return np.concatenate(sides)


class ReachableSet:
    """IK image of the workspace widened by ``widen_rad``; ``contains(l1, l2, margin)``
    is True iff (l1, l2) lies inside it or within ``margin`` metres (Euclidean) of it, for
    any ``margin`` up to ``max_margin_m`` (the map is built for that one)."""

    def __init__(self, geom: kinematics.Geometry, widen_rad: float, max_margin_m: float,
                 cell_m: float = CELL_M):
        if not (max_margin_m >= 0.0 and widen_rad >= 0.0 and cell_m > 0.0):
            raise ValueError('widen_rad and max_margin_m must be >= 0, cell_m > 0')
        self.widen_rad, self.max_margin_m, self.cell_m = float(widen_rad), float(max_margin_m), cell_m
        poses = boundary_poses(geom, widen_rad)
        self.polygon = kinematics.inverse_kinematics(geom, poses[:, 0], poses[:, 1])  # (N, 2)
        a, b = self.polygon, np.roll(self.polygon, -1, axis=0)  # edge k: a[k] -> b[k]
        pad = max_margin_m + 2 * cell_m
        self._x0, self._y0 = float(a[:, 0].min() - pad), float(a[:, 1].min() - pad)
        nx = int(math.ceil((a[:, 0].max() + pad - self._x0) / cell_m)) + 1
        ny = int(math.ceil((a[:, 1].max() + pad - self._y0) / cell_m)) + 1
        self._nx, self._ny, self._inv_cell = nx, ny, 1.0 / cell_m
        centres_x = self._x0 + (np.arange(nx) + 0.5) * cell_m
        centres_y = self._y0 + (np.arange(ny) + 0.5) * cell_m
        inside = _rows_inside(a, b, centres_x, centres_y)  # (ny, nx) bool, cell centres
        status = np.where(inside, _IN, _OUT).astype(np.uint8)
        edges = _edges_near_cells(a, b, self._x0, self._y0, cell_m, max_margin_m, nx, ny)
        self._cells: dict[int, tuple] = {}
        for cell, ks in edges.items():
            iy, ix = divmod(cell, nx)
            status[iy, ix] = _BOUNDARY
            cx, cy = float(centres_x[ix]), float(centres_y[iy])
            self._cells[cell] = (cx, cy, bool(inside[iy, ix]),
                                 tuple((float(a[k, 0]), float(a[k, 1]), float(b[k, 0]), float(b[k, 1]))
                                       for k in ks))
        self._status = status.tobytes()  # row-major, one byte per cell
        self.boundary_cells = len(self._cells)

    def contains(self, l1: float, l2: float, margin: float) -> bool:
        """True iff (l1, l2) [m] is in the set or within ``margin`` [m] of it (margin <=
        max_margin_m). Non-finite input is never contained."""
        fx = (l1 - self._x0) * self._inv_cell
        fy = (l2 - self._y0) * self._inv_cell
        if not (0.0 <= fx < self._nx and 0.0 <= fy < self._ny):  # also False for NaN
            return False
        cell = int(fy) * self._nx + int(fx)
        status = self._status[cell]
        if status != _BOUNDARY:
            return status == _IN
        cx, cy, inside, edges = self._cells[cell]
        margin2 = margin * margin
        crossings = 0
        dx, dy = l1 - cx, l2 - cy
        for ax, ay, bx, by in edges:
            ex, ey = bx - ax, by - ay
            # distance from the point to the edge
            px, py = l1 - ax, l2 - ay
            length2 = ex * ex + ey * ey
            t = (px * ex + py * ey) / length2 if length2 > 0.0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            qx, qy = px - t * ex, py - t * ey
            if qx * qx + qy * qy <= margin2:
                return True
            # does the segment centre -> point cross this edge? (parity flips the status)
            s1 = ex * (cy - ay) - ey * (cx - ax)
            s2 = ex * py - ey * px
            if (s1 > 0.0) != (s2 > 0.0):
                s3 = dx * (ay - cy) - dy * (ax - cx)
                s4 = dx * (by - cy) - dy * (bx - cx)
                if (s3 > 0.0) != (s4 > 0.0):
                    crossings += 1
        return inside != bool(crossings & 1)

    def contains_many(self, lengths: np.ndarray, margin: float) -> np.ndarray:
        """``contains`` for each row of ``lengths`` (N, 2): for tests and tools."""
        return np.array([self.contains(float(l1), float(l2), margin) for l1, l2 in lengths], bool)


def _rows_inside(a: np.ndarray, b: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Even-odd test of every (xs[j], ys[i]) against the polygon of edges a -> b, one
    horizontal scan line per row (half-open rule: an edge counts for y in [low, high))."""
    out = np.zeros((len(ys), len(xs)), bool)
    ya, yb = a[:, 1], b[:, 1]
    low, high = np.minimum(ya, yb), np.maximum(ya, yb)
    for i, y in enumerate(ys):
        k = np.flatnonzero((low <= y) & (y < high))
        if k.size == 0:
            continue
        t = (y - ya[k]) / (yb[k] - ya[k])
        xcross = np.sort(a[k, 0] + t * (b[k, 0] - a[k, 0]))
        out[i] = (np.searchsorted(xcross, xs, side='right') % 2) == 1
    return out


def _edges_near_cells(a, b, x0, y0, cell, margin, nx, ny) -> dict[int, list[int]]:
    """{cell index: edges whose bounding box, widened by ``margin``, meets that cell}: every
    edge within ``margin`` of a point of the cell, or crossing it, is listed for it."""
    lo = np.floor((np.minimum(a, b) - margin - (x0, y0)) / cell).astype(int)
    hi = np.floor((np.maximum(a, b) + margin - (x0, y0)) / cell).astype(int)
    span = int(np.max(hi - lo)) + 1
    offsets = np.arange(span)
    ix = lo[:, 0, None, None] + offsets[None, :, None]
    iy = lo[:, 1, None, None] + offsets[None, None, :]
    keep = (ix <= hi[:, 0, None, None]) & (iy <= hi[:, 1, None, None])
    keep &= (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    edge = np.broadcast_to(np.arange(len(a))[:, None, None], keep.shape)[keep]
    cells = (np.broadcast_to(iy, keep.shape)[keep] * nx + np.broadcast_to(ix, keep.shape)[keep])
    order = np.argsort(cells, kind='stable')
    cells, edge = cells[order], edge[order]
    starts = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
    ends = np.r_[starts[1:], len(cells)]
    return {int(cells[s]): edge[s:e].tolist() for s, e in zip(starts, ends)}
