"""Pictures for reports and the README (matplotlib, Agg backend)."""

from __future__ import annotations

import numpy as np

from bevnav.perception.pointcloud import BEVGrid, pillar_index


def _figure_to_array(fig) -> np.ndarray:
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return rgba[..., :3].copy()


def bev_image(cloud, path=None, encoder=None, grid=None) -> np.ndarray:
    """Bird's-eye view of one cloud ``(N, 3)`` (base_link): pillar occupancy and max height,
    and, given a :class:`~bevnav.perception.SparseDenseBEV` ``encoder``, the 3 channels of its
    BEV map ``f_bev`` with the strongest peak (the ones global max pooling picks up most).

    Forward (x) points up, left (y) points left, as seen from above. Returns the picture as an
    ``(H, W, 3)`` uint8 array; writes it as a PNG too when ``path`` is given.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    grid = grid or (encoder.grid if encoder is not None else BEVGrid())
    points = torch.as_tensor(np.asarray(cloud, dtype=np.float32))
    if points.dim() == 3:
        points = points[0]
    ix, iy, valid = pillar_index(points, grid)
    ix, iy, z = ix[valid].numpy(), iy[valid].numpy(), points[valid, 2].numpy()
    count = np.zeros(grid.shape)
    np.add.at(count, (ix, iy), 1)
    height = np.full(grid.shape, np.nan)
    np.fmax.at(height, (ix, iy), z)

    def view(a):  # canvas (ix, iy) -> image: ix up, iy (left) to the left
        return a[::-1, ::-1]

    extent = (grid.y_range[1], grid.y_range[0], grid.x_range[0], grid.x_range[1])
    panels = [("pillar occupancy (points, log)", view(np.log1p(count)), "viridis"),
              ("max height per pillar (m)", view(height), "plasma")]
    if encoder is not None:
        with torch.no_grad():
            param = next(encoder.parameters())
            _, bev = encoder(points.to(param.device), return_bev=True)
        bev = bev[0].float().cpu().numpy()
        for c in np.argsort(bev.reshape(len(bev), -1).max(1))[::-1][:3]:
            panels.append((f"f_bev channel {c} (max {bev[c].max():.2f})", view(bev[c]), "magma"))

    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.3), dpi=100,
                             squeeze=False)
    for ax, (title, img, cmap) in zip(axes[0], panels):
        ax.imshow(img, cmap=cmap, extent=extent, interpolation="nearest", aspect="equal")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("y (m, left +)", fontsize=7)
        ax.set_ylabel("x (m, forward)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    image = _figure_to_array(fig)
    plt.close(fig)
    if path is not None:
        import pathlib

        import imageio.v3 as iio

        pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(path, image)
    return image
