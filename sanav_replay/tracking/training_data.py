"""Training samples for the robot cascade: simulator renders or user image folders.

Window geometry: the detector's square window (``window_px``, 24 x 24) is centred on the
robot centre and its side is ``marker diameter / marker_fraction`` image pixels, so the
light marker disc fills ``marker_fraction`` of the window and the dark body square (which
rotates with the heading) shows around it. The marker itself is rotation-symmetric, but
the body under it is not, so positives are rendered at uniformly random headings.

Positives: the robot at random poses / headings inside random maps (shipped scenarios plus
random extra obstacles, so it also appears next to bright obstacle edges), random floor
gray, illumination drift, shadow and sensor noise, cut out at a small random offset and
scale (jitter) and resampled to the window exactly like the detector's image pyramid
(bilinear). Negatives: whole frames scanned at the detector's scales — robot-free frames,
and frames with the robot where every window centred within ``exclusion_fraction`` of a
window side from the robot centre is skipped (so off-centre and partial views of the robot
are negatives: the detector learns to localise).

Everything is drawn from one seeded Generator: the same recipe gives the same samples.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sanav_replay.errors import BadInputError
from sanav_replay.tracking.boost import (
    BoostParams,
    Cascade,
    boost_params_from_dict,
    boost_params_to_dict,
)
from sanav_replay.tracking.haar import integral_images
from sanav_replay.world import Lighting, Noise, Obstacle, Pose2D, Scenario, load_scenario

MARKER_DISC_DIAMETER_M = 0.24
"""Diameter of the robot's light top marker (brief: disc radius 0.12 m)."""

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".tif", ".tiff")


@dataclass(frozen=True)
class SampleParams:
    """How the training windows are generated from the simulator."""

    scenarios: tuple[str, ...] = ("case1", "case2", "widegap", "nopath")
    cameras: int = 16
    """Number of (map variant, lighting, noise, camera seed) combinations rendered."""
    positives: int = 4000
    negative_frames_empty: int = 40
    negative_frames_with_robot: int = 80
    marker_fraction: float = 0.8
    """Marker disc diameter / window side."""
    jitter_shift: float = 0.05
    """Uniform random offset of the window centre, as a fraction of the window side."""
    jitter_scale: float = 0.08
    """Uniform random relative change of the window side."""
    exclusion_fraction: float = 0.35
    """Negative windows centred closer than this (x window side) to the robot are skipped."""
    positive_clearance_m: float = 0.1
    """Robot centres are at least this far from obstacle bounds (so bright edges enter the window)."""
    size_range: tuple[float, float] = (0.8, 1.25)
    """Window sizes scanned for negatives, relative to the expected window side."""
    scale_factor: float = 1.1
    max_negatives_per_image: int = 60
    extra_obstacles: tuple[int, int] = (0, 4)
    floor_gray: tuple[int, int] = (55, 90)
    gain_drift: tuple[float, float] = (0.0, 0.16)
    pixel_sigma: tuple[float, float] = (1.5, 5.0)


@dataclass(frozen=True)
class TrainingRecipe:
    """Everything that determines a trained cascade: retraining with it reproduces the XML."""

    seed: int = 20240605
    samples: SampleParams = field(default_factory=SampleParams)
    boost: BoostParams = field(default_factory=BoostParams)

    def to_dict(self) -> dict[str, Any]:
        s = asdict(self.samples)
        for key in ("scenarios", "extra_obstacles", "size_range", "floor_gray", "gain_drift", "pixel_sigma"):
            s[key] = list(s[key])
        return {"format": "sanav.cascade_recipe/1", "seed": self.seed, "samples": s,
                "boost": boost_params_to_dict(self.boost)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainingRecipe:
        try:
            s = dict(data.get("samples", {}))
            for key in ("scenarios", "extra_obstacles", "size_range", "floor_gray", "gain_drift", "pixel_sigma"):
                if key in s:
                    s[key] = tuple(s[key])
            return cls(seed=int(data.get("seed", 0)), samples=SampleParams(**s),
                       boost=boost_params_from_dict(data.get("boost", {})))
        except (TypeError, ValueError) as exc:
            raise BadInputError(f"cascade recipe is invalid ({exc})",
                                hint="compare it with sanav_replay/data/robot_cascade_recipe.json") from None

    @classmethod
    def from_json(cls, text: str) -> TrainingRecipe:
        try:
            return cls.from_dict(json.loads(text))
        except json.JSONDecodeError as exc:
            raise BadInputError(f"cascade recipe is not JSON ({exc})") from None


# -- simulator samples ------------------------------------------------------------------------
def _random_scenario(base: Scenario, params: SampleParams, rng: np.random.Generator) -> Scenario:
    u, v = base.map_size_m
    extra = []
    for k in range(int(rng.integers(params.extra_obstacles[0], params.extra_obstacles[1] + 1))):
        extra.append(Obstacle(
            id=100 + k,
            center_xy_m=(float(rng.uniform(0.2, u - 0.2)), float(rng.uniform(0.2, v - 0.2))),
            size_xy_m=(float(rng.uniform(0.1, 0.6)), float(rng.uniform(0.1, 0.6))),
            angle_rad=float(rng.uniform(0, math.pi)),
        ))
    lighting = Lighting(
        floor_gray=int(rng.integers(params.floor_gray[0], params.floor_gray[1] + 1)),
        obstacle_gray=int(rng.integers(220, 246)),
        gain_drift=float(rng.uniform(*params.gain_drift)),
        shadow=bool(rng.random() < 0.7),
    )
    noise = Noise(pixel_sigma=float(rng.uniform(*params.pixel_sigma)))
    return replace(base, obstacles=base.obstacles + tuple(extra), lighting=lighting, noise=noise)


def _free_pose(scenario: Scenario, rng: np.random.Generator, clearance_m: float = 0.2) -> Pose2D:
    """A random pose whose centre is at least ``clearance_m`` from every obstacle's bounds."""
    u, v = scenario.map_size_m
    for _ in range(200):
        x, y = rng.uniform(0.15, u - 0.15), rng.uniform(0.15, v - 0.15)
        ok = all(
            not (b[0] - clearance_m < x < b[2] + clearance_m and b[1] - clearance_m < y < b[3] + clearance_m)
            for b in (o.bounds_m() for o in scenario.obstacles)
        )
        if ok:
            return Pose2D(float(x), float(y), float(rng.uniform(0, 2 * math.pi)))
    return Pose2D(float(u / 2), float(v / 2), float(rng.uniform(0, 2 * math.pi)))


def _cameras(params: SampleParams, rng: np.random.Generator) -> Iterator[tuple[Any, Scenario]]:
    from sanav_replay.sim.camera import OverheadCamera  # the simulator is only needed for training

    bases = [load_scenario(name) for name in params.scenarios]
    for k in range(params.cameras):
        scenario = _random_scenario(bases[k % len(bases)], params, rng)
        yield OverheadCamera(scenario, seed=int(rng.integers(2**31))), scenario


def expected_marker_diameter_px(camera: Any, pose: Pose2D) -> float:
    """Marker disc diameter (px) at a pose, from the simulator's ground-truth box."""
    _, _, w, h = camera.robot_box_px(pose)
    return (w + h) / 2.0


def resample_window(gray: np.ndarray, center_px: tuple[float, float], side_px: float,
                    window_px: tuple[int, int]) -> np.ndarray:
    """The square of side ``side_px`` centred at ``center_px`` resampled (bilinear) to the window."""
    win_w, win_h = window_px
    s = side_px / win_w
    # window pixel (u, v) samples image point centre + ((u, v) - (W-1)/2) * s
    M = np.array([[s, 0.0, center_px[0] - (win_w - 1) / 2.0 * s],
                  [0.0, s, center_px[1] - (win_h - 1) / 2.0 * s]])
    return cv2.warpAffine(gray, M, (win_w, win_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


@dataclass
class RenderedSamples:
    positives: np.ndarray
    """(P, h, w) uint8 positive windows."""
    images: list[np.ndarray] = field(default_factory=list)
    """Gray frames to mine negatives from."""
    exclusions: list[list[tuple[float, float, float]]] = field(default_factory=list)
    """Per image: (x_px, y_px, window side px) of each robot in it."""
    expected_window_px: float = 0.0
    """Typical window side (px) of the robot in the frames."""


def render_training_samples(recipe: TrainingRecipe, rng: np.random.Generator) -> RenderedSamples:
    """Positive windows and negative frames from the simulator (deterministic for ``rng``)."""
    sp = recipe.samples
    window = recipe.boost.window_px
    cams = list(_cameras(sp, rng))
    pos: list[np.ndarray] = []
    sides: list[float] = []
    per_cam = int(math.ceil(sp.positives / len(cams)))
    for camera, scenario in cams:
        for _ in range(per_cam):
            if len(pos) >= sp.positives:
                break
            pose = _free_pose(scenario, rng, clearance_m=sp.positive_clearance_m)
            frame = camera.render(pose, float(rng.uniform(0.0, 60.0)))
            gray = frame[:, :, 0]
            side = expected_marker_diameter_px(camera, pose) / sp.marker_fraction
            sides.append(side)
            centre = camera.project([pose.x_m, pose.y_m])[0]
            jitter = side * sp.jitter_shift
            c = (float(centre[0] + rng.uniform(-jitter, jitter)), float(centre[1] + rng.uniform(-jitter, jitter)))
            pos.append(resample_window(gray, c, side * (1.0 + rng.uniform(-sp.jitter_scale, sp.jitter_scale)), window))
    images: list[np.ndarray] = []
    exclusions: list[list[tuple[float, float, float]]] = []
    for k in range(sp.negative_frames_empty + sp.negative_frames_with_robot):
        camera, scenario = cams[k % len(cams)]
        t = float(rng.uniform(0.0, 60.0))
        if k < sp.negative_frames_empty:
            images.append(camera.render(None, t)[:, :, 0].copy())
            exclusions.append([])
        else:
            pose = _free_pose(scenario, rng, clearance_m=sp.positive_clearance_m)
            images.append(camera.render(pose, t)[:, :, 0].copy())
            centre = camera.project([pose.x_m, pose.y_m])[0]
            side = expected_marker_diameter_px(camera, pose) / sp.marker_fraction
            exclusions.append([(float(centre[0]), float(centre[1]), side)])
    return RenderedSamples(np.array(pos, dtype=np.uint8), images, exclusions, float(np.median(sides)))


# -- user folders -----------------------------------------------------------------------------
def _image_files(folder: str | Path) -> list[Path]:
    path = Path(folder)
    if not path.is_dir():
        raise BadInputError(f"image folder {path} does not exist", hint="give a folder of images")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise BadInputError(f"image folder {path} holds no images",
                            hint=f"put {', '.join(IMAGE_SUFFIXES)} files there")
    return files


def _read_gray(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise BadInputError(f"cannot read image {path}", hint="the file is damaged or not an image")
    return img


def frame_key(path: Path) -> str:
    """The frame a label-folder file comes from: 'f000123' for f000123.png and f000123_2.png."""
    return path.stem.split("_", 1)[0]


def load_positive_folder(folder: str | Path, window_px: tuple[int, int],
                         exclude: frozenset[str] = frozenset()) -> np.ndarray:
    """Positive windows from a folder of crops (each image is one robot, centred, any size);
    files of the frames in ``exclude`` (:func:`frame_key`) are left out."""
    out = np.zeros((0, window_px[1], window_px[0]), dtype=np.uint8)
    files = [p for p in _image_files(folder) if frame_key(p) not in exclude]
    if files:
        out = np.array([cv2.resize(_read_gray(p), window_px, interpolation=cv2.INTER_AREA) for p in files],
                       dtype=np.uint8)
    return out


ROBOTS_FILE = "robots.json"
"""In a negatives folder: ``{image file name: [[x_px, y_px, window side px], ...]}`` — where a
robot is in that image; windows centred near it are not mined (``exclusion_fraction``)."""


def load_negative_folder(folder: str | Path, exclude: frozenset[str] = frozenset()) -> list[np.ndarray]:
    """Gray images to mine negatives from (robot-free, or with the robots in ``robots.json``);
    the frames in ``exclude`` are left out."""
    return [_read_gray(p) for p in _image_files(folder) if frame_key(p) not in exclude]


HELDOUT_EVERY = 5
"""Own-robot training (``sanav label`` folders) holds out every this-many-th labelled frame:
its positives, negative image and negative crops train nothing and judge both cascades."""


@dataclass(frozen=True)
class HeldOutFrames:
    """Labelled frames of the user's own robot kept out of training (``negatives/`` images with
    the robot's centre and window side from ``robots.json``)."""

    keys: frozenset[str]
    """Their :func:`frame_key` s (left out of every training folder)."""
    frames: list[np.ndarray]
    centers_px: list[tuple[float, float]]
    marker_diameters_px: list[float]


def heldout_frames(negatives_dir: str | Path, marker_fraction: float,
                   every: int = HELDOUT_EVERY) -> HeldOutFrames | None:
    """Every ``every``-th image of a label ``negatives/`` folder that has one robot in its
    ``robots.json`` (None when there are fewer than 2 such, e.g. a robot-free folder)."""
    labelled = [(p, robots[0]) for p, robots in zip(_image_files(negatives_dir),
                                                    negative_folder_exclusions(negatives_dir), strict=True)
                if len(robots) == 1]
    chosen = labelled[every - 1::every]
    if len(chosen) < 2:
        return None
    return HeldOutFrames(frozenset(frame_key(p) for p, _ in chosen), [_read_gray(p) for p, _ in chosen],
                         [(x, y) for _, (x, y, _) in chosen], [side * marker_fraction for _, (_, _, side) in chosen])


def negative_folder_exclusions(folder: str | Path, exclude: frozenset[str] = frozenset(),
                               ) -> list[list[tuple[float, float, float]]]:
    """Per image of :func:`load_negative_folder` (same order, same ``exclude``): the robots
    ``robots.json`` lists."""
    path = Path(folder) / ROBOTS_FILE
    robots: dict[str, Any] = {}
    if path.is_file():
        try:
            robots = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise BadInputError(f"{path} is not JSON ({exc})") from None
    try:
        return [[(float(x), float(y), float(side)) for x, y, side in robots.get(p.name, [])]
                for p in _image_files(folder) if frame_key(p) not in exclude]
    except (TypeError, ValueError):
        raise BadInputError(f"{path} must map image names to [[x_px, y_px, side_px], ...]") from None


# -- hard-negative mining ---------------------------------------------------------------------
def window_sides_px(expected_px: float, size_range: Sequence[float], scale_factor: float,
                    window_px: tuple[int, int]) -> list[float]:
    """Window sides (px) the detector scans: win * factor^k within the size range."""
    lo, hi = expected_px * size_range[0], expected_px * size_range[1]
    sides = []
    factor = 1.0
    while window_px[0] * factor <= hi:
        if window_px[0] * factor >= lo:
            sides.append(window_px[0] * factor)
        factor *= scale_factor
    return sides or [expected_px]


class WindowMiner:
    """Scans images at a set of window sides and returns windows a cascade accepts.

    Like OpenCV's detector, each image is resized by ``window / side`` (bilinear) and the
    fixed window slides over it with a 2-pixel step (1 when the scale is above 2).
    """

    def __init__(self, images: Sequence[np.ndarray], exclusions: Sequence[Sequence[tuple[float, float, float]]],
                 sides_px: Sequence[float], window_px: tuple[int, int], exclusion_fraction: float,
                 max_per_image: int) -> None:
        self.window_px = window_px
        self.max_per_image = max_per_image
        self._levels: list[tuple[np.ndarray, np.ndarray]] = []
        win_w, win_h = window_px
        for img, excl in zip(images, exclusions, strict=True):
            for side in sides_px:
                scale = side / win_w
                size = (int(round(img.shape[1] / scale)), int(round(img.shape[0] / scale)))
                if size[0] <= win_w or size[1] <= win_h:
                    continue
                small = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
                step = 1 if scale > 2.0 else 2
                ys, xs = np.mgrid[0:size[1] - win_h:step, 0:size[0] - win_w:step]
                # int16 window origins (a level is far below 32k px): a quarter of int64's memory
                # for the millions of windows of a long labelled run; the evaluators widen them
                offs = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.int16)
                centre = (offs + (win_w / 2.0, win_h / 2.0)) * scale
                keep = np.ones(len(offs), dtype=bool)
                for cx, cy, rside in excl:
                    keep &= np.hypot(centre[:, 0] - cx, centre[:, 1] - cy) > exclusion_fraction * rside
                self._levels.append((small, offs[keep]))

    @property
    def windows(self) -> int:
        return int(sum(len(level[1]) for level in self._levels))

    def mine(self, cascade: Cascade | None, count: int, rng: np.random.Generator) -> tuple[np.ndarray, int, int]:
        """Windows the cascade accepts (at most ``max_per_image`` per image level), the windows
        scanned and the accepted count among them (the false-alarm rate's numerator)."""
        win_w, win_h = self.window_px
        found: list[np.ndarray] = []
        scanned = accepted = 0
        order = rng.permutation(len(self._levels))
        per_level = max(1, self.max_per_image)
        for li in order:
            small, offs = self._levels[li]
            ii, sq = integral_images(small)
            if cascade is None:
                from sanav_replay.tracking.haar import window_norm_factors

                _, valid = window_norm_factors(ii, sq, self.window_px, offs)
                hits = offs[valid]
                scanned += int(valid.sum())
            else:
                res = cascade.evaluate_integrals(ii, sq, offs)
                hits = offs[res.passed]
                scanned += int(res.valid.sum())
            accepted += len(hits)
            if len(hits) > per_level:
                hits = hits[np.sort(rng.choice(len(hits), per_level, replace=False))]
            found.extend(small[y:y + win_h, x:x + win_w] for x, y in hits)
            if len(found) >= count:
                break
        if not found:
            return np.zeros((0, win_h, win_w), dtype=np.uint8), scanned, accepted
        return np.array(found[:count], dtype=np.uint8), scanned, accepted


class FixedAndMined:
    """Negatives from fixed crops (every one the cascade still accepts, first) topped up by a
    :class:`WindowMiner`; the false-alarm counts cover both."""

    def __init__(self, crops: np.ndarray, miner: WindowMiner | None) -> None:
        self.crops = crops
        self.miner = miner

    def mine(self, cascade: Cascade | None, count: int, rng: np.random.Generator) -> tuple[np.ndarray, int, int]:
        from sanav_replay.tracking.haar import window_norm_factors

        win_h, win_w = self.crops.shape[1:] if len(self.crops) else (0, 0)
        if len(self.crops):
            if cascade is None:
                ii, sq = integral_images(self.crops)
                _, passed = window_norm_factors(ii, sq, (win_w, win_h))
                valid = passed
            else:
                res = cascade.evaluate_patches(self.crops)
                passed, valid = res.passed, res.valid
            fixed = self.crops[passed][:count]
            scanned, accepted = int(valid.sum()), int(passed.sum())
        else:
            fixed, scanned, accepted = self.crops, 0, 0
        if self.miner is None or len(fixed) >= count:
            return fixed, scanned, accepted
        mined, m_scanned, m_accepted = self.miner.mine(cascade, count - len(fixed), rng)
        windows = np.concatenate([fixed, mined]) if len(fixed) else mined
        return windows, scanned + m_scanned, accepted + m_accepted


def check_given_data(positives_dir: str | Path | None, negatives_dir: str | Path | None,
                     negative_crops_dir: str | Path | None, window_side_px: float | None) -> None:
    """What training on given data only (``train-detector --only``) needs, checked before any work."""
    if positives_dir is None or (negatives_dir is None and negative_crops_dir is None):
        raise BadInputError("training on given data only needs positives and negatives",
                            hint="give --positives and --negatives or --negative-crops (e.g. from sanav label)")
    if negatives_dir is not None and not (window_side_px and window_side_px > 0):
        raise BadInputError("training on given data only needs the robot's window side in pixels",
                            hint="give --window-side PX (sanav label writes it to label.json)")


def train_from_recipe(
    recipe: TrainingRecipe,
    *,
    positives_dir: str | Path | None = None,
    negatives_dir: str | Path | None = None,
    negative_crops_dir: str | Path | None = None,
    only_given: bool = False,
    window_side_px: float | None = None,
    progress: Any = None,
    exclude: frozenset[str] = frozenset(),
) -> tuple[Cascade, list[Any]]:
    """Render (or load) the samples of a recipe and train the cascade. Deterministic.

    User folders add to the simulator samples: ``positives_dir`` crops (each one robot,
    centred, the window's framing), ``negatives_dir`` images to mine negatives from
    (robot-free, or with the robots listed in its ``robots.json``), ``negative_crops_dir`` fixed negative windows (any size; resized to the window).
    ``only_given``: no simulator renders, only the folders (``positives_dir`` and a negative
    folder required); the user images are then scanned at windows around ``window_side_px``
    (the typical window side of the robot in the user's frames, e.g. from ``sanav label``).
    ``progress`` is called with each :class:`~sanav_replay.tracking.boost.StageReport`.
    ``exclude``: frames (:func:`frame_key`) of the folders left out (held-out frames).
    """
    from sanav_replay.tracking.boost import train_cascade

    rng = np.random.default_rng(recipe.seed)
    window = recipe.boost.window_px
    if only_given:
        check_given_data(positives_dir, negatives_dir, negative_crops_dir, window_side_px)
        samples = RenderedSamples(np.zeros((0, window[1], window[0]), np.uint8), [], [], float(window_side_px or 0))
    else:
        samples = render_training_samples(recipe, rng)
    positives = samples.positives
    images, exclusions = list(samples.images), list(samples.exclusions)
    if positives_dir is not None:
        positives = np.concatenate([positives, load_positive_folder(positives_dir, window, exclude)])
    if negatives_dir is not None:
        images += load_negative_folder(negatives_dir, exclude)
        exclusions += negative_folder_exclusions(negatives_dir, exclude)
    expected = float(window_side_px) if window_side_px else samples.expected_window_px
    sides = window_sides_px(expected, recipe.samples.size_range, recipe.samples.scale_factor, window)
    miner = WindowMiner(images, exclusions, sides, window, recipe.samples.exclusion_fraction,
                        recipe.samples.max_negatives_per_image) if images else None
    del images, samples  # the miner keeps the rescaled levels; the full frames are not needed again
    source: Any = miner
    if negative_crops_dir is not None:
        source = FixedAndMined(load_positive_folder(negative_crops_dir, window, exclude), miner)
    metadata = {"marker_fraction": recipe.samples.marker_fraction, "seed": float(recipe.seed)}
    return train_cascade(positives, source, recipe.boost, seed=int(rng.integers(2**31)),
                         progress=progress, metadata=metadata)


@dataclass
class HeldOutSet:
    frames: list[np.ndarray]
    """Gray frames (H, W) uint8."""
    centers_px: list[tuple[float, float] | None]
    diameters_px: list[float]
    poses: list[Pose2D | None]


def render_heldout_set(n_frames: int, seed: int, *, empty_fraction: float = 0.2,
                       scenarios: Sequence[str] = ("case1", "case2", "widegap", "nopath"),
                       cameras: int = 4) -> HeldOutSet:
    """Frames for evaluating a detector: new seeds, lighting, maps and headings (not the recipe's)."""
    from sanav_replay.sim.camera import OverheadCamera

    rng = np.random.default_rng([seed, 0x4E1D])
    params = SampleParams(scenarios=tuple(scenarios))
    cams = []
    for k in range(cameras):
        scenario = _random_scenario(load_scenario(scenarios[k % len(scenarios)]), params, rng)
        cams.append((OverheadCamera(scenario, seed=int(rng.integers(2**31))), scenario))
    out = HeldOutSet([], [], [], [])
    for k in range(n_frames):
        camera, scenario = cams[k % len(cams)]
        t = float(rng.uniform(0.0, 60.0))
        if rng.random() < empty_fraction:
            out.frames.append(camera.render(None, t)[:, :, 0].copy())
            out.centers_px.append(None)
            out.diameters_px.append(float(MARKER_DISC_DIAMETER_M / camera.true_calibration().metres_per_pixel_at(
                (camera.width_px / 2, camera.height_px / 2))))
            out.poses.append(None)
            continue
        pose = _free_pose(scenario, rng, clearance_m=0.16)  # body (0.15 half side) clear of obstacles
        out.frames.append(camera.render(pose, t)[:, :, 0].copy())
        c = camera.project([pose.x_m, pose.y_m])[0]
        out.centers_px.append((float(c[0]), float(c[1])))
        out.diameters_px.append(expected_marker_diameter_px(camera, pose))
        out.poses.append(pose)
    return out
