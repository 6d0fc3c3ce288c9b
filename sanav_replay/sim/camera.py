"""The simulated overhead camera: renders what the real one would see (chapter 5.5, SPEC).

Geometry: a pinhole ``SimCamera.height_m`` above the floor looking straight down, its optical
axis through ``center_xy_m``, rotated ``yaw_deg`` about the vertical, with OpenCV lens
distortion. Camera axes in the floor frame (yaw psi): x_cam = (cos psi, sin psi, 0),
y_cam = (sin psi, -cos psi, 0) (image rows grow towards floor -y), z_cam = (0, 0, -1). So
for a floor point P: P_cam = R (P - C) and the undistorted pixel is K [r1 r2 t] (x, y, 1).

Appearance (the project's fixed interface, tracking trains on it): floor gray ~70 (the area
outside the map ~50), obstacles ~235, the robot a dark 0.30 m square body (~35) with a
rotation-symmetric marker: light disc r 0.12 m (~165), dark ring 0.06-0.085 m (~30), dark
centre dot r 0.025 m. Nothing on the robot exceeds 185 after lighting and noise.

Rendering cost: the static floor + obstacles are drawn once in undistorted space; each frame
copies that canvas, draws the robot, warps to raw (distorted) pixels with a precomputed
fixed-point ``cv2.remap`` map, multiplies a coarse illumination field (gain drift + soft
moving shadow) and adds noise picked from a precomputed bank. Frame k's randomness comes
from a Generator seeded by ``(seed, round(t_s * 1e6))``, so ``render(pose, t)`` is a pure
function of its arguments and the seed.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike

from sanav_replay.calibration import Calibration, board_object_points
from sanav_replay.world import Pose2D, Scenario

# Appearance (gray levels) beyond Scenario.lighting
OUTSIDE_MAP_GRAY = 50
"""Floor gray outside the map rectangle (the lab floor beyond the arena)."""
ROBOT_BODY_GRAY = 35
MARKER_DISC_GRAY = 165
MARKER_DARK_GRAY = 30
ROBOT_BODY_SIZE_M = 0.30
"""Side of the rendered robot body square (the robot in SPEC: 0.30 x 0.30 m)."""
MARKER_DISC_RADIUS_M = 0.12
MARKER_RING_RADII_M = (0.06, 0.085)
MARKER_DOT_RADIUS_M = 0.025
MARKER_STYLES = ("disc", "bullseye")
"""Top markers the simulator can draw. ``disc`` (the chapter's robot, what the shipped cascade
knows): light disc r 0.12 m, dark ring 0.06-0.085 m, dark dot. ``bullseye`` (another team's
robot, same outer size): light ring 0.09-0.12 m, dark ring, light dot r 0.045 m on the dark body."""
_MARKER_LAYERS: dict[str, tuple[tuple[float, int], ...]] = {
    "disc": ((MARKER_DISC_RADIUS_M, MARKER_DISC_GRAY), (MARKER_RING_RADII_M[1], MARKER_DARK_GRAY),
             (MARKER_RING_RADII_M[0], MARKER_DISC_GRAY), (MARKER_DOT_RADIUS_M, MARKER_DARK_GRAY)),
    "bullseye": ((MARKER_DISC_RADIUS_M, MARKER_DISC_GRAY), (0.09, MARKER_DARK_GRAY), (0.045, MARKER_DISC_GRAY)),
}

# Lighting dynamics (Scenario.lighting gives the amplitude and whether a shadow exists)
GAIN_PERIOD_S = 23.0
"""Period of the illumination gain drift; gain = 1 + (gain_drift / 2) sin(2 pi t / period + phase)."""
SHADOW_DEPTH = 0.06
"""Relative darkening at the centre of the moving shadow (obstacles stay >= 235 * 0.96 * 0.94 - 3.5 sigma > 201)."""
SHADOW_RADIUS_M = 0.45
"""Gaussian radius (sigma) of the soft shadow on the floor."""
SHADOW_SPEED_M_S = 0.08
"""How fast the shadow crosses the floor."""
NOISE_BANK_PLANES = 4
NOISE_BANK_PAD_PX = 32
NOISE_CLIP_SIGMA = 3.5
"""Sensor noise is Gaussian clipped at this many sigma (so the robot never exceeds 185 gray)."""

# Checkerboard views
BOARD_BLACK_GRAY = 30
BOARD_WHITE_GRAY = 215
BOARD_BACKGROUND_GRAY = 90
BOARD_IMAGE_FRACTION = 0.40
"""Width of the board's inner-corner span as a fraction of the image width (fronto-parallel)."""
_BOARD_VIEWS = (
    # (tilt about x deg, tilt about y deg, in-plane roll deg, centre offset x, y as image fractions)
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (28.0, 0.0, 5.0, -0.15, -0.12),
    (-28.0, 0.0, -5.0, 0.15, 0.12),
    (0.0, 28.0, 8.0, 0.15, -0.12),
    (0.0, -28.0, -8.0, -0.15, 0.12),
    (20.0, 20.0, 15.0, -0.16, 0.13),
    (-20.0, 20.0, -15.0, 0.16, -0.13),
    (20.0, -20.0, 10.0, 0.16, 0.13),
    (-20.0, -20.0, -10.0, -0.16, -0.13),
    (32.0, 12.0, 0.0, 0.0, 0.14),
    (-12.0, 32.0, 20.0, 0.0, -0.14),
    (10.0, -32.0, -20.0, 0.18, 0.0),
)
_TEXELS_PER_SQUARE = 64
_SUPERSAMPLE = 2


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


class OverheadCamera:
    """Renders 640x480 BGR frames of a scenario; deterministic for a seed."""

    def __init__(self, scenario: Scenario, *, seed: int, marker: str = "disc") -> None:
        if marker not in _MARKER_LAYERS:
            raise ValueError(f"marker {marker!r} is not one of {', '.join(MARKER_STYLES)}")
        self.scenario = scenario
        self.seed = int(seed)
        self.marker = marker
        cam = scenario.camera
        self.width_px, self.height_px = cam.image_size_px
        w, h = self.width_px, self.height_px
        self.K = np.array([[cam.focal_px, 0.0, (w - 1) / 2.0], [0.0, cam.focal_px, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
        self.D = np.array(cam.distortion, dtype=np.float64)
        psi = math.radians(cam.yaw_deg)
        self.R_cam_floor = np.array(
            [[math.cos(psi), math.sin(psi), 0.0], [math.sin(psi), -math.cos(psi), 0.0], [0.0, 0.0, -1.0]]
        )
        C = np.array([cam.center_xy_m[0], cam.center_xy_m[1], cam.height_m])
        t = -self.R_cam_floor @ C
        H_und_from_floor = self.K @ np.column_stack([self.R_cam_floor[:, 0], self.R_cam_floor[:, 1], t])
        H_und_from_floor /= H_und_from_floor[2, 2]
        self._calibration = Calibration(
            camera_matrix=self.K.copy(),
            dist_coeffs=self.D.copy(),
            H_floor_from_undistorted=np.linalg.inv(H_und_from_floor),
            image_size_px=(w, h),
            rms_px=0.0,
        )
        # undistorted canvas position of every raw pixel (exact inverse of the distortion)
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        und = self._calibration.undistort(np.column_stack([uu.ravel(), vv.ravel()]))
        border = 4
        self._pad_x = int(math.ceil(max(0.0, -und[:, 0].min(), und[:, 0].max() - (w - 1)))) + border
        self._pad_y = int(math.ceil(max(0.0, -und[:, 1].min(), und[:, 1].max() - (h - 1)))) + border
        map_x = (und[:, 0] + self._pad_x).reshape(h, w).astype(np.float32)
        map_y = (und[:, 1] + self._pad_y).reshape(h, w).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        self._canvas = self._draw_static()
        # coarse floor coordinates for the illumination field (the shadow is soft)
        gx, gy = np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25))
        self._coarse_floor_m = self._calibration.floor_from_pixel(np.column_stack([gx.ravel(), gy.ravel()]))
        self._coarse_shape = gx.shape
        rng = np.random.default_rng([self.seed, 0x5EED])
        self._gain_phase = float(rng.uniform(0.0, 2.0 * math.pi))
        u_m, v_m = scenario.map_size_m
        self._shadow_start = np.array([rng.uniform(0.0, u_m), rng.uniform(0.0, v_m)])
        heading = rng.uniform(0.0, 2.0 * math.pi)
        self._shadow_dir = np.array([math.cos(heading), math.sin(heading)])
        sigma = float(scenario.noise.pixel_sigma)
        bank = rng.standard_normal((NOISE_BANK_PLANES, h + NOISE_BANK_PAD_PX, w + NOISE_BANK_PAD_PX), dtype=np.float32)
        np.clip(bank, -NOISE_CLIP_SIGMA, NOISE_CLIP_SIGMA, out=bank)
        self._noise_bank = bank * np.float32(sigma)
        self._board_maps: dict[tuple[int, int, float, int], tuple[np.ndarray, np.ndarray]] = {}
        self._ss_normalized: np.ndarray | None = None

    # -- geometry --------------------------------------------------------------------------
    def true_calibration(self) -> Calibration:
        """The simulator's exact K, distortion and floor homography."""
        return self._calibration

    def project(self, xy_m: ArrayLike) -> np.ndarray:
        """Floor metres (N, 2) -> raw (distorted) pixels (N, 2)."""
        return self._calibration.pixel_from_floor(xy_m)

    def robot_box_px(self, pose: Pose2D) -> tuple[int, int, int, int]:
        """Ground-truth (x, y, w, h) raw-pixel box of the marker disc (integer, enclosing)."""
        a = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
        ring = np.column_stack([pose.x_m + MARKER_DISC_RADIUS_M * np.cos(a), pose.y_m + MARKER_DISC_RADIUS_M * np.sin(a)])
        px = self.project(ring)
        x0, y0 = np.floor(px.min(axis=0)).astype(int)
        x1, y1 = np.ceil(px.max(axis=0)).astype(int)
        return int(x0), int(y0), int(x1 - x0), int(y1 - y0)

    def frame_times_s(self, n: int) -> np.ndarray:
        """Capture times (n,) starting at 0: intervals 1/fps with seeded relative jitter."""
        cam = self.scenario.camera
        rng = np.random.default_rng([self.seed, 0xF4A3E])
        rel = 1.0 + cam.frame_interval_jitter * rng.standard_normal(max(n - 1, 0))
        intervals = np.clip(rel, 0.3, 3.0) / cam.fps
        return np.concatenate([[0.0], np.cumsum(intervals)])[:n]

    # -- rendering ---------------------------------------------------------------------------
    def _canvas_px(self, xy_m: np.ndarray) -> np.ndarray:
        """Floor metres -> undistorted canvas pixels (with the pad offset)."""
        und = self._calibration.undistorted_from_floor(xy_m)
        return und + (self._pad_x, self._pad_y)

    def _canvas_scale_px_per_m(self) -> float:
        cam = self.scenario.camera
        return cam.focal_px / cam.height_m

    def _draw_static(self) -> np.ndarray:
        light = self.scenario.lighting
        shape = (self.height_px + 2 * self._pad_y, self.width_px + 2 * self._pad_x)
        canvas = np.full(shape, OUTSIDE_MAP_GRAY, dtype=np.uint8)
        u_m, v_m = self.scenario.map_size_m
        _fill(canvas, self._canvas_px(np.array([[0.0, 0.0], [u_m, 0.0], [u_m, v_m], [0.0, v_m]])), light.floor_gray)
        for ob in self.scenario.obstacles:
            _fill(canvas, self._canvas_px(ob.corners_m()), light.obstacle_gray)
        return canvas

    def _draw_robot(self, canvas: np.ndarray, pose: Pose2D) -> None:
        half = ROBOT_BODY_SIZE_M / 2.0
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        body = local @ np.array([[c, -s], [s, c]]).T + (pose.x_m, pose.y_m)
        _fill(canvas, self._canvas_px(body), ROBOT_BODY_GRAY)
        centre = self._canvas_px(np.array([[pose.x_m, pose.y_m]]))[0]
        k = self._canvas_scale_px_per_m()
        for radius_m, gray in _MARKER_LAYERS[self.marker]:
            _disc(canvas, centre, radius_m * k, gray)

    def illumination(self, t_s: float) -> np.ndarray:
        """Relative illumination (H, W) float32 at time t: gain drift times the soft shadow."""
        light = self.scenario.lighting
        gain = 1.0 + 0.5 * light.gain_drift * math.sin(2.0 * math.pi * t_s / GAIN_PERIOD_S + self._gain_phase)
        coarse = np.full(self._coarse_shape, gain, dtype=np.float32)
        if light.shadow:
            centre = self._shadow_centre_m(t_s)
            d2 = np.sum((self._coarse_floor_m - centre) ** 2, axis=1).reshape(self._coarse_shape)
            coarse *= (1.0 - SHADOW_DEPTH * np.exp(-0.5 * d2 / SHADOW_RADIUS_M**2)).astype(np.float32)
        return cv2.resize(coarse, (self.width_px, self.height_px), interpolation=cv2.INTER_LINEAR)

    def _shadow_centre_m(self, t_s: float) -> np.ndarray:
        """The shadow bounces across the map (a triangle wave along its direction in x and y)."""
        u_m, v_m = self.scenario.map_size_m
        p = self._shadow_start + self._shadow_dir * SHADOW_SPEED_M_S * t_s
        size = np.array([u_m, v_m])
        q = np.mod(p, 2.0 * size)
        return np.where(q > size, 2.0 * size - q, q)

    def _frame_rng(self, t_s: float) -> np.random.Generator:
        key = int(round(t_s * 1e6)) & 0xFFFF_FFFF_FFFF_FFFF
        return np.random.default_rng([self.seed, key])

    def render(self, robot_pose: Pose2D | None, t_s: float) -> np.ndarray:
        """The frame captured at time ``t_s`` with the robot at ``robot_pose`` (None: no robot).

        (H, W, 3) uint8 BGR; identical for identical (seed, pose, t_s).
        """
        if robot_pose is None:
            canvas = self._canvas
        else:
            canvas = self._canvas.copy()
            self._draw_robot(canvas, robot_pose)
        raw = cv2.remap(canvas, self._map1, self._map2, cv2.INTER_LINEAR)
        rng = self._frame_rng(t_s)
        plane = int(rng.integers(NOISE_BANK_PLANES))
        dy, dx = (int(v) for v in rng.integers(NOISE_BANK_PAD_PX, size=2))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        noise = self._noise_bank[plane, dy : dy + self.height_px, dx : dx + self.width_px]
        lit = cv2.multiply(raw, self.illumination(t_s), dtype=cv2.CV_32F)
        out = cv2.scaleAdd(noise, sign, lit)
        gray = cv2.convertScaleAbs(out)
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)

    # -- checkerboards -----------------------------------------------------------------------
    def board_pose(self, board: tuple[int, int], square_m: float, pose_index: int) -> tuple[np.ndarray, np.ndarray]:
        """(R_cam_board (3, 3), t_cam_board (3,)) of calibration view ``pose_index``.

        The board origin is its first inner corner, x along its columns, z into the board.
        Views cycle through a fixed set of tilts and image positions (well-conditioned).
        """
        rx, ry, rz, ox, oy = _BOARD_VIEWS[pose_index % len(_BOARD_VIEWS)]
        cycle = pose_index // len(_BOARD_VIEWS)
        if cycle:  # later cycles: perturb the set deterministically
            rng = np.random.default_rng([self.seed, 0xB0A4D, pose_index])
            rx, ry, rz = rx + rng.uniform(-6, 6), ry + rng.uniform(-6, 6), rz + rng.uniform(-20, 20)
            ox, oy = ox + rng.uniform(-0.04, 0.04), oy + rng.uniform(-0.04, 0.04)
        cols, rows = board
        span_m = (cols - 1) * square_m
        f = self.K[0, 0]
        z = f * span_m / (BOARD_IMAGE_FRACTION * self.width_px)
        R = _rot_z(math.radians(rz)) @ _rot_y(math.radians(ry)) @ _rot_x(math.radians(rx))
        centre_local = np.array([(cols - 1) * square_m / 2.0, (rows - 1) * square_m / 2.0, 0.0])
        centre_cam = np.array([ox * self.width_px * z / f, oy * self.height_px * z / f, z])
        return R, centre_cam - R @ centre_local

    def board_corners_px(self, board: tuple[int, int], square_m: float, pose_index: int) -> np.ndarray:
        """True raw-pixel positions (cols*rows, 2) of the inner corners in view ``pose_index``."""
        R, t = self.board_pose(board, square_m, pose_index)
        rvec, _ = cv2.Rodrigues(R)
        pts, _ = cv2.projectPoints(board_object_points(board, square_m).astype(np.float64), rvec, t, self.K, self.D)
        return pts.reshape(-1, 2)

    def render_checkerboard(self, board: tuple[int, int], square_m: float, pose_index: int) -> np.ndarray:
        """A calibration view: a planar board (``board`` = inner corners cols x rows) held under the camera.

        Rendered by casting every (2x supersampled) raw pixel through the exact inverse distortion
        onto the board plane and sampling a board texture; (H, W, 3) uint8 BGR with seeded noise.
        """
        cols, rows = board
        texture = _board_texture(board)
        R, t = self.board_pose(board, square_m, pose_index)
        # normalized undistorted ray (x, y, 1) ~ [r1 r2 t] (bx, by, 1): a homography to the board,
        # then board metres -> texels: tex = (b / square + 2) * texels_per_square - 0.5
        board_from_ray = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t]))
        n = float(_TEXELS_PER_SQUARE)
        texel_from_board = np.array([[n / square_m, 0.0, 2.0 * n - 0.5], [0.0, n / square_m, 2.0 * n - 0.5], [0, 0, 1.0]])
        tex_map = cv2.perspectiveTransform(self._supersampled_rays(), texel_from_board @ board_from_ray)
        big = cv2.remap(texture, tex_map, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=BOARD_BACKGROUND_GRAY)
        img = cv2.resize(big, (self.width_px, self.height_px), interpolation=cv2.INTER_AREA).astype(np.float32)
        rng = np.random.default_rng([self.seed, 0xC4EC, pose_index, cols, rows])
        img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(self.scenario.noise.pixel_sigma)
        return cv2.cvtColor(cv2.convertScaleAbs(img), cv2.COLOR_GRAY2BGR)

    def _supersampled_rays(self) -> np.ndarray:
        """Normalized undistorted coordinates (H*s, W*s, 2) float32 of the supersampled raw pixel grid."""
        if self._ss_normalized is None:
            s = _SUPERSAMPLE
            us = (np.arange(self.width_px * s) + 0.5) / s - 0.5
            vs = (np.arange(self.height_px * s) + 0.5) / s - 0.5
            uu, vv = np.meshgrid(us, vs)
            und = self._calibration.undistort(np.column_stack([uu.ravel(), vv.ravel()]))
            xn = (und[:, 0] - self.K[0, 2]) / self.K[0, 0]
            yn = (und[:, 1] - self.K[1, 2]) / self.K[1, 1]
            self._ss_normalized = np.stack([xn, yn], axis=1).reshape(vs.size, us.size, 2).astype(np.float32)
        return self._ss_normalized


def _board_texture(board: tuple[int, int]) -> np.ndarray:
    """Board texture: (cols+1) x (rows+1) squares plus a one-square white margin, 64 texels per square."""
    cols, rows = board
    n = _TEXELS_PER_SQUARE
    jj, ii = np.meshgrid(np.arange(rows + 3), np.arange(cols + 3), indexing="ij")
    # square (i, j) of the padded grid; the board's squares are 1..cols+1 x 1..rows+1
    inside = (ii >= 1) & (ii <= cols + 1) & (jj >= 1) & (jj <= rows + 1)
    black = inside & ((ii + jj) % 2 == 0)
    cells = np.where(black, BOARD_BLACK_GRAY, BOARD_WHITE_GRAY).astype(np.uint8)
    return np.kron(cells, np.ones((n, n), dtype=np.uint8))


_SHIFT = 8
_SCALE = float(1 << _SHIFT)


def _fill(canvas: np.ndarray, pts_px: np.ndarray, gray: int) -> None:
    """Anti-aliased filled polygon with sub-pixel vertices."""
    fixed = np.round(pts_px * _SCALE).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(canvas, [fixed], int(gray), lineType=cv2.LINE_AA, shift=_SHIFT)


def _disc(canvas: np.ndarray, centre_px: np.ndarray, radius_px: float, gray: int) -> None:
    """Anti-aliased filled disc with sub-pixel centre and radius."""
    c = (int(round(centre_px[0] * _SCALE)), int(round(centre_px[1] * _SCALE)))
    cv2.circle(canvas, c, int(round(radius_px * _SCALE)), int(gray), thickness=-1, lineType=cv2.LINE_AA, shift=_SHIFT)
