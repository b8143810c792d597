"""Point-cloud operations: the BEV grid, cropping to it, pillar indices, random shift.

Clouds are in base_link (x forward, y left, z up, metres), shaped ``(N, 3)`` or ``(B, N, 3)``.
Env clouds are padded with ``(0, 0, 0)`` rows; the default grid starts at z = 0.05 so the
padding falls outside it and the crop drops it.
"""

from __future__ import annotations

import dataclasses

import torch

from bevnav.perception.config import from_dict, to_dict


@dataclasses.dataclass(frozen=True)
class BEVGrid:
    """The bird's-eye-view grid: a box in base_link cut into square vertical pillars.

    A point ``(x, y, z)`` is inside when ``x_min <= x < x_max``, ``y_min <= y < y_max`` and
    ``z_min <= z <= z_max``; its pillar is ``(floor((x - x_min) / cell), floor((y - y_min) / cell))``.
    The canvas is ``(H, W) = (nx, ny)``: rows run along x (forward), columns along y (left).
    The default is DESIGN.md's: 64 x 128 pillars of 0.15 m (paper section III-F uses the same
    0.15 m pillar and a 19.2 m lateral range; our forward range is the camera's 9.6 m half).
    """

    x_range: tuple[float, float] = (0.0, 9.6)
    y_range: tuple[float, float] = (-9.6, 9.6)
    z_range: tuple[float, float] = (0.05, 2.1)
    cell: float = 0.15

    def __post_init__(self):
        for name in ("x_range", "y_range", "z_range"):
            lo, hi = getattr(self, name)
            if not hi > lo:
                raise ValueError(f"BEVGrid.{name}: need min < max, got {(lo, hi)}")
        if self.cell <= 0:
            raise ValueError(f"BEVGrid.cell: must be positive, got {self.cell}")
        for name in ("x_range", "y_range"):
            lo, hi = getattr(self, name)
            n = (hi - lo) / self.cell
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"BEVGrid.{name}: length {hi - lo} is not a multiple of cell {self.cell}")

    @property
    def nx(self) -> int:
        """Number of pillars along x (canvas rows, H)."""
        return round((self.x_range[1] - self.x_range[0]) / self.cell)

    @property
    def ny(self) -> int:
        """Number of pillars along y (canvas columns, W)."""
        return round((self.y_range[1] - self.y_range[0]) / self.cell)

    @property
    def shape(self) -> tuple[int, int]:
        """Canvas shape ``(H, W) = (nx, ny)``."""
        return self.nx, self.ny

    def to_dict(self) -> dict:
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "BEVGrid":
        return from_dict(cls, data)


def _as_points(points) -> torch.Tensor:
    points = torch.as_tensor(points)
    if points.dim() not in (2, 3) or points.shape[-1] != 3:
        raise ValueError(f"expected a cloud of shape (N, 3) or (B, N, 3), got {tuple(points.shape)}")
    return points


def pillar_index(points: torch.Tensor, grid: BEVGrid | None = None):
    """Each point's pillar ``(ix, iy)`` (long) and whether it is inside the grid (bool).

    The grid's bounds are first rounded to the points' dtype (so a float32 point written
    ``-9.6`` is on the boundary ``y_min = -9.6``, not 4e-7 outside it); the binning is then done
    in float64, so a point exactly on a cell boundary ``x_min + k * cell`` goes to pillar ``k``
    (half-open cells), never to ``k - 1`` by rounding. ``ix``/``iy`` of points outside the grid
    are clamped into it (so they index safely) and must be ignored through ``valid``.
    """
    grid = grid or BEVGrid()
    points = _as_points(points)

    def bound(v: float) -> float:  # the bound as the points' dtype represents it
        return float(torch.tensor(v, dtype=points.dtype)) if points.is_floating_point() else v

    p = points.double()
    fx = torch.floor((p[..., 0] - bound(grid.x_range[0])) / grid.cell)
    fy = torch.floor((p[..., 1] - bound(grid.y_range[0])) / grid.cell)
    z = p[..., 2]
    valid = ((fx >= 0) & (fx < grid.nx) & (fy >= 0) & (fy < grid.ny)
             & (z >= bound(grid.z_range[0])) & (z <= bound(grid.z_range[1])))
    ix = fx.clamp(0, grid.nx - 1).long()
    iy = fy.clamp(0, grid.ny - 1).long()
    return ix, iy, valid


def in_grid(points: torch.Tensor, grid: BEVGrid | None = None) -> torch.Tensor:
    """Boolean mask ``(N,)`` or ``(B, N)``: which points lie inside the BEV grid."""
    return pillar_index(points, grid)[2]


def crop(points, grid: BEVGrid | None = None) -> torch.Tensor:
    """Crop a cloud to the BEV grid.

    ``(N, 3)`` -> ``(M, 3)``: the points inside. ``(B, N, 3)`` -> ``(B, N, 3)``: the points
    outside are replaced by the padding row ``(0, 0, 0)``, so the batch stays rectangular (the
    default grid excludes the origin, so padding stays out of every later crop).
    """
    points = _as_points(points)
    valid = in_grid(points, grid)
    if points.dim() == 2:
        return points[valid]
    return points * valid.unsqueeze(-1).to(points.dtype)


def random_shift(points: torch.Tensor, magnitude: float = 0.01,
                 generator: torch.Generator | None = None) -> torch.Tensor:
    """Shift each cloud by one uniform offset ``U(-magnitude, magnitude)^3`` (paper: 0.01 m;
    the official code: 0.1 m), batched on the points' device.

    Padding rows ``(0, 0, 0)`` stay padding: shifted, they could enter the grid (z >= 0.05)
    and become phantom obstacles. ``generator`` (on the points' device) makes it reproducible.
    """
    points = _as_points(points)
    batched = points.dim() == 3
    if not batched:
        points = points.unsqueeze(0)
    shift = torch.rand((points.shape[0], 1, 3), generator=generator, device=points.device,
                       dtype=points.dtype)
    shift = (2.0 * shift - 1.0) * magnitude
    real = (points != 0).any(dim=-1, keepdim=True)
    out = torch.where(real, points + shift, points)
    return out if batched else out[0]


def pad_cloud(points, n: int = 1024) -> torch.Tensor:
    """Pad with ``(0, 0, 0)`` rows (or truncate) a single ``(M, 3)`` cloud to ``(n, 3)``."""
    points = _as_points(points)
    out = points.new_zeros((n, 3))
    m = min(n, points.shape[0])
    out[:m] = points[:m]
    return out


