"""The 3D scene: the snake, its trail, the guidance arrow, the path, the drawing aids."""
from __future__ import annotations

import math

import numpy as np

from snakevhc.app.dashboard.drawing import mm
from snakevhc.sim.state import link_positions

TRAIL_MAX = 4000
TRAIL_STEP = 0.01   # [m] a new trail point every 1 cm of CM motion
TRAIL_JUMP = 0.5    # [m] a jump this large (reset, reload) starts a new trail piece, never a chord
GRID_HALF = 12.0    # [m] the ground grid spans [-12, 12] m in x and y
GRID_CELL = 0.5     # [m] thin lines
GRID_SECTION = 2.0  # [m] bold lines


def box_mesh(lx, ly, lz):
    """Vertices and faces of a box centred at the origin."""
    x, y, z = lx / 2, ly / 2, lz / 2
    v = np.array([[-x, -y, -z], [x, -y, -z], [x, y, -z], [-x, y, -z],
                  [-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z]], np.float32)
    f = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.uint32)
    return v, f


def grid_lines(half: float, step: float, z: float, skip: float | None = None) -> np.ndarray:
    """(m, 2, 3) segments of a square grid over [-half, half]^2 at height z, a line every `step`
    (lines on multiples of `skip` left out: they are drawn bolder by another grid)."""
    k = np.arange(-round(half / step), round(half / step) + 1) * step
    if skip is not None:
        k = k[np.abs(np.round(k / skip) * skip - k) > 1e-9]
    a = np.full_like(k, -half)
    b = np.full_like(k, half)
    zz = np.full_like(k, z)
    vertical = np.stack([np.c_[k, a, zz], np.c_[k, b, zz]], axis=1)
    horizontal = np.stack([np.c_[a, k, zz], np.c_[b, k, zz]], axis=1)
    return np.concatenate([vertical, horizontal]).astype(np.float32)


def segments(P, z, max_gap=math.inf):
    """(m, 2, 3) line segments through the points P (n, 2) at height z, none longer than max_gap."""
    P = np.asarray(P, float).reshape(-1, 2)
    Q = np.c_[P, np.full(len(P), z)]
    S = np.stack([Q[:-1], Q[1:]], axis=1)
    if math.isfinite(max_gap) and len(S):
        S = S[np.hypot(*(S[:, 1, :2] - S[:, 0, :2]).T) <= max_gap]
    return S.astype(np.float32)


class SnakeScene:
    """Owns the scene handles; push() draws one pose."""

    def __init__(self, server):
        self.server = server
        s = server.scene
        s.set_up_direction("+z")
        # a flat top-down view needs no shadows or environment map (software WebGL renders 2-3x faster)
        s.configure_default_lights(enabled=True, cast_shadow=False)
        s.configure_environment_map(hdri=None)
        server.initial_camera.position = (0.0, -1e-3, 7.5)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        # the ground grid as thin line segments, not viser's grid: that one is a shader over a plane that
        # fills the view, the costliest part of a frame on a software renderer (~35 % of it, measured)
        s.add_line_segments("/ground/cells", grid_lines(GRID_HALF, GRID_CELL, -0.02, skip=GRID_SECTION),
                            (222, 222, 222), thickness=1.0, thickness_units="screen")
        s.add_line_segments("/ground/sections", grid_lines(GRID_HALF, GRID_SECTION, -0.019),
                            (170, 170, 170), thickness=1.5, thickness_units="screen")
        self.links_h = self.joints_h = self.trail_h = self.path_h = None
        self.preview_h = self.drawn_h = None
        self.aids = []
        self.arrow_h = s.add_arrows("/mu", np.array([[[0, 0, 0.05], [0.01, 0, 0.05]]], np.float32),
                                    (230, 20, 20), shaft_radius=0.025, head_radius=0.06, head_length=0.12)
        self.trail = []
        self.n_links = None
        self.epoch = None
        self.pushes = 0
        self._last_pose = None

    def _make_links(self, N, l):
        s = self.server.scene
        for h in (self.links_h, self.joints_h):
            if h is not None:
                h.remove()
        v, f = box_mesh(2 * l * 0.92, 0.07, 0.04)
        col = np.tile(np.array([[70, 170, 90]], np.uint8), (N, 1))
        col[-1] = (220, 50, 50)  # the head (link N)
        self.links_h = s.add_batched_meshes_simple("/snake/links", v, f, np.tile([[1.0, 0, 0, 0]], (N, 1)),
                                                   np.zeros((N, 3)), batched_colors=col, lod="off",
                                                   cast_shadow=False, receive_shadow=False, material="toon3")
        self.joints_h = s.add_point_cloud("/snake/joints", np.zeros((max(N - 1, 1), 3), np.float32), (20, 20, 20),
                                          point_size=0.025, point_shape="circle")
        self.n_links = N

    def push(self, th, p, l, epoch, tele=None, t=None):
        """Draw the pose (theta, p); skip it if nothing moved since the last push."""
        key = (epoch, t)
        if key == self._last_pose and self.n_links == len(th):
            return False
        self._last_pose = key
        N = len(th)
        if epoch != self.epoch:
            self.epoch = epoch
            self.trail.clear()
        X, Y = link_positions(th, p, l)
        pos = np.c_[X, Y, np.full(N, 0.02)].astype(np.float32)
        wxyz = np.c_[np.cos(th / 2), np.zeros(N), np.zeros(N), np.sin(th / 2)].astype(np.float32)
        ends = np.c_[X + l * np.cos(th), Y + l * np.sin(th)]
        joints = np.c_[ends[:-1], np.full(N - 1, 0.045)].astype(np.float32)
        if not self.trail or math.dist(self.trail[-1], p) > TRAIL_STEP:
            self.trail.append((float(p[0]), float(p[1])))
            if len(self.trail) > TRAIL_MAX:
                del self.trail[: len(self.trail) - TRAIL_MAX]
        with self.server.atomic():
            if self.n_links != N:
                self._make_links(N, l)
            self.links_h.batched_positions = pos
            self.links_h.batched_wxyzs = wxyz
            self.joints_h.points = joints
            if tele is not None and math.isfinite(tele.get("theta_ref", math.nan)) \
                    and math.isfinite(tele.get("v_ref", math.nan)):
                a = tele["theta_ref"]
                L = min(3.0, 10.0 * abs(tele["v_ref"]))  # the distance mu would cover in 10 s
                self.arrow_h.points = np.array([[[p[0], p[1], 0.06],
                                                 [p[0] + L * math.cos(a), p[1] + L * math.sin(a), 0.06]]], np.float32)
            if self.pushes % 10 == 0 and len(self.trail) > 1:
                seg = segments(np.array(self.trail), 0.01, TRAIL_JUMP)
                if len(seg):
                    if self.trail_h is None:
                        self.trail_h = self.server.scene.add_line_segments("/trail", seg, (120, 120, 120),
                                                                           thickness=0.012)
                    else:
                        self.trail_h.points = seg
        self.pushes += 1
        return True

    def clear_trail(self):
        self.trail.clear()
        self._last_pose = None

    def draw_path(self, path):
        try:
            S = path.sample(800)
        except Exception:  # noqa: BLE001
            return
        if self.path_h is not None:
            self.path_h.remove()
        self.path_h = self.server.scene.add_line_segments("/path", segments(S, 0.005), (40, 90, 200),
                                                          thickness=0.025)

    def draw_points(self, P, preview):
        s = self.server.scene
        for h in (self.drawn_h, self.preview_h):
            if h is not None:
                h.remove()
        self.drawn_h = self.preview_h = None
        if len(P):
            pts = np.c_[P, np.full(len(P), 0.03)].astype(np.float32)
            self.drawn_h = s.add_point_cloud("/draw/points", pts, (30, 30, 30), point_size=0.08,
                                             point_shape="circle")
        if preview is not None:
            self.preview_h = s.add_line_segments("/draw/preview", segments(preview.sample(600), 0.025),
                                                 (255, 140, 0), thickness=0.035)

    def drawing_aids(self, on: bool, points=()):
        """Axis labels every 2 m, a 1 m scale bar, and each drawn point's number (the newest one
        with its coordinates in mm) while drawing; the page script adds the pointer's coordinates
        and a scale bar that follows the zoom (:mod:`snakevhc.app.dashboard.cursor`)."""
        for h in self.aids:
            h.remove()
        self.aids = []
        if not on:
            return
        s = self.server.scene
        for v in range(-6, 7, 2):
            self.aids.append(s.add_label(f"/aids/x{v}", f"x = {v} m", position=(v, -4.9, 0.0)))
            self.aids.append(s.add_label(f"/aids/y{v}", f"y = {v} m", position=(-6.6, v, 0.0)))
        bar = np.array([[[4.5, -5.5, 0.03], [5.5, -5.5, 0.03]]], np.float32)
        self.aids.append(s.add_line_segments("/aids/bar", bar, (0, 0, 0), thickness=0.05))
        self.aids.append(s.add_label("/aids/bar_label", "1 m", position=(5.0, -5.3, 0.03)))
        n = len(points)
        for k, (x, y) in enumerate(points, start=1):
            text = f"{k}: ({mm(x)}, {mm(y)}) m" if k == n else str(k)
            self.aids.append(s.add_label(f"/aids/point{k}", text, position=(x + 0.1, y + 0.1, 0.05)))
