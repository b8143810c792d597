"""Pictures of a :class:`~bevnav.sim.world.BatchedWorld`: one env, top-down, beside its point cloud.

Left panel, the world from above (metres, x right, y up): static prisms in grey (darker =
taller; prisms whose bottom is above the robot's height, such as a table top, as dashed
outlines since the robot passes under them), the episode's random boxes in brown, pedestrians
as orange discs with a heading tick, the robot (blue disc with heading), its camera frustum,
the goal (star inside the goal-radius circle), the trajectory and the current sensor points
moved to the world frame, coloured by height.

Right panel, the same cloud in base_link seen from above: x forward up the image, y left to
the left, coloured by height, with the BEV grid's range box (DESIGN.md: x in [0, 9.6),
y in [-9.6, 9.6)).

Matplotlib without pyplot (a ``Figure`` on an Agg canvas, no global state, no display): the
static geometry is drawn once, every frame only moves the artists that change, so a frame
costs a few tens of milliseconds (videos need >= 10 frames/s).
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection, PatchCollection, PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from bevnav.sim.world import to_world

__all__ = ["Renderer", "BEV_RANGE", "box_corners"]

# BEV grid range in base_link: x_min, x_max, y_min, y_max (DESIGN.md defaults).
BEV_RANGE = (0.0, 9.6, -9.6, 9.6)
Z_RANGE = (0.0, 2.1)  # colour scale of point heights (the BEV grid's z range, from the floor)
CMAP = "viridis"

ROBOT_COLOUR = "#1f5fd6"  # also found by the tests
PED_COLOUR = "#f08a24"
RANDOM_BOX_COLOUR = "#9c6b3c"
GOAL_COLOUR = "#2ca02c"
TRAJ_COLOUR = "#4a90e2"
POINT_COLOUR = "#e4261c"  # sensor points in the world view (height colours vanish on dark walls)
FRUSTUM_COLOUR = "#1f5fd6"


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, 4, 2) footprint corners of oriented boxes (N, 7) = cx, cy, yaw, hx, hy, z0, z1."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    c, s = np.cos(b[:, 2]), np.sin(b[:, 2])
    sx = np.array([1.0, -1.0, -1.0, 1.0])
    sy = np.array([1.0, 1.0, -1.0, -1.0])
    lx = b[:, 3:4] * sx[None]  # (N, 4) local corners
    ly = b[:, 4:5] * sy[None]
    x = b[:, 0:1] + c[:, None] * lx - s[:, None] * ly
    y = b[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], axis=2)


def _grey(z1: np.ndarray, z_max: float) -> np.ndarray:
    """Grey fill per prism top height: light for low furniture, dark for tall walls."""
    g = 0.78 - 0.5 * np.clip(np.asarray(z1) / max(z_max, 1e-6), 0.0, 1.0)
    return np.stack([g, g, g, np.ones_like(g)], axis=1)


class Renderer:
    """Draws env ``e`` of a world into an RGB ``(H, W, 3)`` uint8 array, ``size`` = (W, H) pixels.

    ``draw(e, points, trajectory)``: ``points`` the (N, 3) base_link cloud of env ``e`` (all-zero
    padding rows are dropped) or None; ``trajectory`` a list of world (x, y) positions since the
    episode's start (its length - 1 is shown as the step count). The static geometry is the
    same in every env and drawn once; everything else is read from the world on each call.
    """

    def __init__(self, world, size: tuple[int, int] = (1280, 640), goal_radius: float = 0.2,
                 frustum_length: float = 3.0, dpi: int = 100, scenario=None):
        self.world = world
        self.scenario = scenario or world.scenario  # the static world drawn (envs may each have their own)
        self.goal_radius = float(goal_radius)
        W, H = int(size[0]), int(size[1])
        self.size = (W, H)
        self.fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        self.norm = Normalize(*Z_RANGE)
        cfg = world.sensor.cfg
        self.frustum_length = min(float(frustum_length), float(cfg.max_range))
        self._build_world_axes()
        self._build_cloud_axes()
        self.title = self.fig.text(0.5, 0.965, "", ha="center", va="center", fontsize=12)
        # blitting: everything that changes per frame is animated (left out of the full draw,
        # which is done once and cached) and drawn over the cached background each frame
        self._dynamic = [self._frustum, self._rboxes, self._traj, self._world_pts, self._peds, self._ped_heads,
                         self._goal_disc, self._goal, self._robot, self._robot_head, self._cloud, self._cloud_goal,
                         self._cloud_goal_arrow, self.title, self.info]
        for a in self._dynamic:
            a.set_animated(True)
        self._background = None

    # ----------------------------------------------------------------------------------
    def _build_world_axes(self) -> None:
        w, sc = self.world, self.scenario
        ax = self.ax_world = self.fig.add_axes([0.04, 0.15, 0.54, 0.76])
        x0, x1, y0, y1 = sc.extent
        m = 0.02 * max(x1 - x0, y1 - y0)
        ax.set_xlim(x0 - m, x1 + m)
        ax.set_ylim(y0 - m, y1 + m)
        ax.set_aspect("equal", adjustable="box")
        ax.set_facecolor("#fbfbf8")
        ax.tick_params(labelsize=8)
        ax.set_xlabel("x (m)", fontsize=9, labelpad=1)
        ax.set_ylabel("y (m)", fontsize=9, labelpad=1)

        # static prisms, low ones first so tall walls stay on top; overhead ones as outlines
        boxes, cyls = sc.boxes, sc.cylinders
        z_max = max(float(boxes[:, 6].max()) if len(boxes) else 1.0, float(cyls[:, 4].max()) if len(cyls) else 1.0)
        overhead = boxes[:, 5] > w.robot.height
        solid = boxes[~overhead]
        order = np.argsort(solid[:, 6], kind="stable")
        solid = solid[order]
        ax.add_collection(PolyCollection(box_corners(solid), facecolors=_grey(solid[:, 6], z_max),
                                         edgecolors=_grey(solid[:, 6], z_max) * [0.7, 0.7, 0.7, 1], linewidths=0.5,
                                         zorder=2))
        if overhead.any():
            ax.add_collection(PolyCollection(box_corners(boxes[overhead]), facecolors="none", edgecolors="0.45",
                                             linestyles="--", linewidths=0.8, zorder=2))
        if len(cyls):
            ax.add_collection(PatchCollection([Circle((c[0], c[1]), c[2]) for c in cyls],
                                              facecolors=_grey(cyls[:, 4], z_max), edgecolors="0.3",
                                              linewidths=0.5, zorder=2.1))

        # per-frame artists
        self._rboxes = PolyCollection([], facecolors=RANDOM_BOX_COLOUR, edgecolors="#5a3a1c", linewidths=0.6,
                                      zorder=2.2)
        ax.add_collection(self._rboxes)
        pr = float(w.pedestrian_radius)
        self._peds = EllipseCollection([2 * pr], [2 * pr], [0.0], units="xy", offsets=np.zeros((0, 2)),
                                       offset_transform=ax.transData, facecolors=PED_COLOUR, edgecolors="#8a4a0c",
                                       linewidths=0.6, zorder=3)
        ax.add_collection(self._peds)
        self._ped_heads = LineCollection([], colors="#5a2a00", linewidths=1.2, zorder=3.1)
        ax.add_collection(self._ped_heads)
        self._frustum = Polygon(np.zeros((3, 2)), closed=True, facecolor=FRUSTUM_COLOUR, alpha=0.12,
                                edgecolor=FRUSTUM_COLOUR, linewidth=0.6, zorder=1.5)
        ax.add_patch(self._frustum)
        (self._traj,) = ax.plot([], [], "-", color=TRAJ_COLOUR, linewidth=1.4, alpha=0.9, zorder=3.5)
        self._world_pts = ax.scatter(np.zeros(0), np.zeros(0), s=2.0, color=POINT_COLOUR, linewidths=0, zorder=4)
        self._goal_disc = Circle((0, 0), max(self.goal_radius, 0.05), facecolor=(0.17, 0.63, 0.17, 0.25),
                                 edgecolor="#0e4d0e", linewidth=1.0, linestyle="--", zorder=5.1)
        ax.add_patch(self._goal_disc)
        (self._goal,) = ax.plot([], [], "*", color=GOAL_COLOUR, markersize=11, markeredgecolor="#0e4d0e",
                                markeredgewidth=0.6, zorder=5)
        self._robot = Circle((0, 0), w.robot.radius, facecolor=ROBOT_COLOUR, edgecolor="#0b2a66", linewidth=1.0,
                             zorder=6)
        ax.add_patch(self._robot)
        (self._robot_head,) = ax.plot([], [], "-", color="white", linewidth=1.8, solid_capstyle="round", zorder=6.1)

        handles = [Patch(facecolor="0.3", label="wall / static (darker = taller)")]
        if overhead.any():
            handles.append(Patch(facecolor="none", edgecolor="0.45", linestyle="--",
                                 label="overhead (robot passes under)"))
        if w.num_random_boxes:
            handles.append(Patch(facecolor=RANDOM_BOX_COLOUR, label="random box"))
        if w.crowd is not None:
            handles.append(Line2D([], [], marker="o", linestyle="", color=PED_COLOUR, markeredgecolor="#8a4a0c",
                                  label="pedestrian"))
        handles += [Line2D([], [], marker="o", linestyle="", color=ROBOT_COLOUR, label="robot"),
                   Line2D([], [], marker="*", linestyle="", color=GOAL_COLOUR, markersize=10,
                          label=f"goal ({self.goal_radius:g} m radius dashed)"),
                   Line2D([], [], color=TRAJ_COLOUR, label="trajectory"),
                   Patch(facecolor=FRUSTUM_COLOUR, alpha=0.2, label="sensor field of view"),
                   Line2D([], [], marker=".", linestyle="", color=POINT_COLOUR, label="sensor points")]
        self.fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.04, 0.0), ncol=5, fontsize=8,
                        frameon=False, handlelength=1.4, columnspacing=1.2)

    def _build_cloud_axes(self) -> None:
        cfg = self.world.sensor.cfg
        ax = self.ax_cloud = self.fig.add_axes([0.63, 0.49, 0.35, 0.40])
        bx0, bx1, by0, by1 = BEV_RANGE
        reach = max(bx1, by1) + 0.9
        # x (forward) up, y (left) to the left: the horizontal axis is y, inverted
        ax.set_xlim(reach, -reach)
        ax.set_ylim(-1.5, reach)
        ax.set_aspect("equal", adjustable="box")
        ax.set_facecolor("#f4f4f4")
        ax.tick_params(labelsize=8)
        ax.set_xlabel("y (m, left +)", fontsize=9, labelpad=1)
        ax.set_ylabel("x (m, forward)", fontsize=9, labelpad=1)
        ax.set_title(f"{cfg.name} point cloud in base_link (from above)", fontsize=10)
        ax.add_patch(Rectangle((by0, bx0), by1 - by0, bx1 - bx0, facecolor="none", edgecolor="k", linestyle="--",
                               linewidth=0.9, zorder=1))
        ax.text(by1 - 0.2, bx1 - 0.2, "BEV grid", fontsize=8, ha="left", va="top", color="0.25")
        # field of view rays of the sensor
        h = cfg.hfov / 2
        L = reach * 2
        ax.plot([L * math.sin(h), 0, -L * math.sin(h)], [L * math.cos(h), 0, L * math.cos(h)], ":", color="0.5",
                linewidth=0.8, zorder=1)
        r = self.world.robot.radius
        ax.add_patch(Circle((0, 0), r, facecolor=ROBOT_COLOUR, edgecolor="#0b2a66", zorder=5))
        ax.plot([0, 0], [0, r], "-", color="white", linewidth=1.5, zorder=5.1)
        self._cloud = ax.scatter(np.zeros(0), np.zeros(0), s=3, c=np.zeros(0), cmap=CMAP, norm=self.norm,
                                 linewidths=0, zorder=3)
        (self._cloud_goal,) = ax.plot([], [], "*", color=GOAL_COLOUR, markersize=12, markeredgecolor="#0e4d0e",
                                      zorder=4, clip_on=True)
        self._cloud_goal_arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0), zorder=4,
                                             arrowprops=dict(arrowstyle="->", color=GOAL_COLOUR, lw=1.5))
        cax = self.fig.add_axes([0.66, 0.36, 0.29, 0.025])
        cb = self.fig.colorbar(self._cloud, cax=cax, orientation="horizontal")
        cb.set_label("point height z (m)", fontsize=9, labelpad=1)
        cb.ax.tick_params(labelsize=8)
        self.info = self.fig.text(0.805, 0.22, "", ha="center", va="center", fontsize=9, family="monospace")

    # ----------------------------------------------------------------------------------
    def draw(self, e: int, points: np.ndarray | None = None, trajectory=None) -> np.ndarray:
        """Render env ``e``; returns RGB ``(H, W, 3)`` uint8."""
        w = self.world
        pose = w.pose[e]
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)

        self._rboxes.set_verts(box_corners(w.random_boxes(e)))
        if w.crowd is not None:
            ppos = w.crowd.pos[e]
            head = w.crowd.heading[e]
            self._peds.set_offsets(ppos)
            pr = float(w.pedestrian_radius)
            tip = ppos + 1.6 * pr * np.stack([np.cos(head), np.sin(head)], axis=1)
            self._ped_heads.set_segments(np.stack([ppos, tip], axis=1))

        self._robot.center = (x, y)
        r = w.robot.radius
        self._robot_head.set_data([x, x + r * c], [y, y + r * s])
        cfg = w.sensor.cfg
        mx, my = cfg.mount[0], cfg.mount[1]
        ox, oy = x + c * mx - s * my, y + s * mx + c * my
        ang = th + np.linspace(-cfg.hfov / 2, cfg.hfov / 2, 24)
        L = self.frustum_length
        self._frustum.set_xy(np.concatenate([[[ox, oy]], np.stack([ox + L * np.cos(ang), oy + L * np.sin(ang)], 1)]))

        gx, gy = float(w.goal[e, 0]), float(w.goal[e, 1])
        self._goal.set_data([gx], [gy])
        self._goal_disc.center = (gx, gy)
        traj = np.asarray(trajectory if trajectory else [(x, y)], dtype=np.float64).reshape(-1, 2)
        self._traj.set_data(traj[:, 0], traj[:, 1])

        if points is not None:
            p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
            p = p[np.any(p != 0.0, axis=1)]  # drop padding rows
        else:
            p = np.zeros((0, 3))
        self._world_pts.set_offsets(to_world(p, pose)[:, :2] if len(p) else np.zeros((0, 2)))
        self._cloud.set_offsets(np.stack([p[:, 1], p[:, 0]], axis=1))
        self._cloud.set_array(p[:, 2])

        # goal in base_link: a star when inside the view, else an arrow at the panel's edge
        dist, herr = w.goal_polar()[e]
        gbx, gby = dist * math.cos(herr), dist * math.sin(herr)
        reach = max(BEV_RANGE[1], BEV_RANGE[3]) + 0.9
        if abs(gby) < reach and -1.5 < gbx < reach:
            self._cloud_goal.set_data([gby], [gbx])
            self._cloud_goal_arrow.set_visible(False)
        else:
            self._cloud_goal.set_data([], [])
            k = 0.85 * reach / max(abs(gbx), abs(gby), 1e-9)
            self._cloud_goal_arrow.xy = (gby * k, gbx * k)
            self._cloud_goal_arrow.set_position((gby * k * 0.8, gbx * k * 0.8))
            self._cloud_goal_arrow.set_visible(True)

        steps = max(len(trajectory) - 1, 0) if trajectory else 0
        ped = f", {w.num_pedestrians} pedestrians" if w.num_pedestrians else ""
        self.title.set_text(f"{w.scenario.name}{ped}  |  env {e}  |  step {steps}  (t = {steps * w.robot.dt:.1f} s)"
                            f"  |  goal {dist:.2f} m")
        v, om = w.vel[e]
        cloud = (f"{len(np.unique(p, axis=0))} distinct returns in the {len(points)}-point cloud"
                 if points is not None else "no point cloud")
        self.info.set_text(f"goal {dist:5.2f} m @ {math.degrees(herr):+6.1f} deg   v {v:4.2f} m/s   w {om:+5.2f} rad/s"
                           f"\n{cloud}")

        if self._background is None:
            self.canvas.draw()
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        else:
            self.canvas.restore_region(self._background)
        for a in self._dynamic:
            self.fig.draw_artist(a)
        buf = np.asarray(self.canvas.buffer_rgba())
        return np.ascontiguousarray(buf[:, :, :3])

    def close(self) -> None:
        """Release the figure (the renderer must not be used afterwards)."""
        if self.fig is not None:
            self.fig.clear()
            self.fig = None
            self.canvas = None
