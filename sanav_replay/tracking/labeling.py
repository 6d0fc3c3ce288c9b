"""Bootstrap a detector's training set from a log: follow the robot from one box.

From a box (x, y, w, h, raw pixels) around the robot's top marker on one frame, an OpenCV
contrib tracker (CSRT by default) follows the robot forward through the log. Each step is
checked forward-backward: a fresh tracker started on the new frame at the new box must
come back to the previous position within ``fb_tolerance`` x the marker size; where it does
not (or the tracker reports failure) labelling stops, so no crop is taken where the
tracker is unsure.

Framing (the detector's, see :mod:`sanav_replay.tracking.training_data`): a window of side
``marker diameter / marker_fraction`` centred on the robot, resampled bilinearly to the
cascade window. The marker's size in pixels follows the calibration across the floor:
``d(p) = d(p0) * mpp(p0) / mpp(p)`` (metres per pixel at the initial and current position).

Writes into the output folder: ``positives/`` (window crops, each jittered ``augment``
times and turned by a random right-angle rotation / mirror — valid views of a robot seen
from straight above), ``negatives/`` (every ``negative_every``-th labelled frame, with
the robot's position in ``robots.json``, so training mines every window not centred on the
robot — robot-free windows and partial views), ``negative_crops/`` (windows centred off the robot: fixed negatives),
``preview.png`` (a montage of the un-jittered crops) and ``label.json``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from sanav_replay.calibration import Calibration
from sanav_replay.errors import BadInputError, UsageError
from sanav_replay.tracking.label_names import LABEL_FILE, TRACKERS
from sanav_replay.tracking.training_data import ROBOTS_FILE, resample_window


@dataclass(frozen=True)
class LabelParams:
    """How the robot is followed and the crops are cut."""

    tracker: str = "csrt"
    fb_tolerance: float = 0.2
    """Stop when the forward-backward error exceeds this fraction of the marker diameter."""
    marker_fraction: float = 0.8
    """Marker diameter / window side (the shipped cascade's framing)."""
    window_px: tuple[int, int] = (24, 24)
    augment: int = 4
    """Jittered crops per labelled frame (the first one un-jittered)."""
    jitter_shift: float = 0.05
    """Uniform random offset of the window centre, fraction of the window side."""
    jitter_scale: float = 0.08
    negative_every: int = 1
    """Every n-th labelled frame gives negative images."""
    off_centre: int = 2
    """Negative crops per labelled frame: windows centred off the robot (partial views), so the
    detector learns to localise (the recipe's exclusion_fraction for simulator frames)."""
    off_centre_range: tuple[float, float] = (0.2, 0.9)
    """Their centre offset from the robot, x window side."""
    max_frames: int | None = None
    seed: int = 0


DEFAULT_LABEL_PARAMS = LabelParams()


@dataclass(frozen=True)
class LabelResult:
    out_dir: Path
    first_frame: int
    last_frame: int
    """Index of the last labelled frame (inclusive)."""
    frames_labelled: int
    stopped: str
    """'end of log', 'max frames', or why the tracker was unsure."""
    positives: int
    negatives: int
    negative_crops: int
    window_side_px: float
    """Median window side of the crops (px): the size `train-detector --only` mines at."""
    marker_diameter_px: float


@dataclass(frozen=True)
class Followed:
    index: int
    center_px: tuple[float, float]
    diameter_px: float


def make_tracker(name: str) -> cv2.Tracker:
    """An OpenCV contrib tracker by name (csrt, kcf, mil)."""
    def csrt() -> cv2.Tracker:
        p = cv2.TrackerCSRT.Params()
        p.template_size = 100  # ~2x faster than the default 200 on 40 px markers, same boxes
        p.use_gray = True
        p.use_color_names = False
        return cv2.TrackerCSRT.create(p)

    factories = {
        "csrt": csrt,
        "kcf": lambda: cv2.TrackerKCF.create(),
        "mil": lambda: cv2.TrackerMIL.create(),
    }
    if name not in factories:
        raise UsageError(f"tracker {name!r} is not one of {', '.join(TRACKERS)}")
    return factories[name]()


def _box(center: tuple[float, float], side: float) -> tuple[int, int, int, int]:
    s = max(int(round(side)), 4)
    return int(round(center[0] - s / 2)), int(round(center[1] - s / 2)), s, s


def _center(box: Iterable[float]) -> tuple[float, float]:
    x, y, w, h = (float(v) for v in box)
    return x + w / 2.0, y + h / 2.0


def follow(frames: Iterable[tuple[int, np.ndarray]], box_px: tuple[int, int, int, int], calibration: Calibration,
           params: LabelParams) -> Iterator[Followed | str]:
    """Follow the robot through (index, gray) frames from ``box_px`` on the first one.

    Yields a :class:`Followed` per frame it is sure of, then one string: why it stopped.
    """
    it = iter(frames)
    first = next(it, None)
    if first is None:
        yield "no frames"
        return
    index, gray = first
    h_img, w_img = gray.shape[:2]
    x, y, w, h = box_px
    if w < 4 or h < 4 or x < 0 or y < 0 or x + w > w_img or y + h > h_img:
        raise UsageError(f"--box {x},{y},{w},{h} is not inside the {w_img}x{h_img} px frame",
                         hint="give X,Y,W,H of a box around the robot's marker")
    c0 = _center(box_px)
    d0 = (w + h) / 2.0
    mpp0 = calibration.metres_per_pixel_at(c0)

    def diameter(c: tuple[float, float]) -> float:
        return d0 * mpp0 / calibration.metres_per_pixel_at(c)

    tracker = make_tracker(params.tracker)
    prev = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    tracker.init(prev, tuple(int(v) for v in box_px))
    center = c0
    yield Followed(index, c0, d0)
    count = 1
    for index, gray in it:
        if params.max_frames is not None and count >= params.max_frames:
            yield "max frames"
            return
        cur = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
        ok, found = tracker.update(cur)
        if not ok:
            yield f"tracker lost the robot at frame {index}"
            return
        new = _center(found)
        d = diameter(new)
        back = make_tracker(params.tracker)
        back.init(cur, _box(new, d))
        ok_b, found_b = back.update(prev)
        err = math.hypot(*(a - b for a, b in zip(_center(found_b), center, strict=True))) if ok_b else math.inf
        if err > params.fb_tolerance * d:
            yield f"unsure at frame {index} (forward-backward error {err:.1f} px > {params.fb_tolerance * d:.1f} px)"
            return
        yield Followed(index, new, d)
        prev, center = cur, new
        count += 1
    yield "end of log"


def _dihedral(window: np.ndarray, k: int) -> np.ndarray:
    out = np.rot90(window, k % 4)
    return np.ascontiguousarray(out[:, ::-1] if k >= 4 else out)


def montage(windows: list[np.ndarray], *, columns: int = 10, zoom: int = 3) -> np.ndarray:
    """The windows tiled in a grid (gray), each enlarged ``zoom`` times, 2 px gaps."""
    if not windows:
        return np.zeros((8, 8), np.uint8)
    wh, ww = windows[0].shape
    rows = int(math.ceil(len(windows) / columns))
    cols = min(columns, len(windows))
    out = np.full((rows * (wh * zoom + 2), cols * (ww * zoom + 2)), 255, np.uint8)
    for k, win in enumerate(windows):
        r, c = divmod(k, columns)
        big = cv2.resize(win, (ww * zoom, wh * zoom), interpolation=cv2.INTER_NEAREST)
        out[r * (wh * zoom + 2):r * (wh * zoom + 2) + wh * zoom, c * (ww * zoom + 2):c * (ww * zoom + 2) + ww * zoom] = big
    return out


def label_frames(frames: Iterable[tuple[int, np.ndarray]], box_px: tuple[int, int, int, int],
                 calibration: Calibration, out_dir: str | Path, params: LabelParams = DEFAULT_LABEL_PARAMS,
                 *, source: str = "") -> LabelResult:
    """Follow the robot through ``frames`` and write the training folders (see module doc)."""
    out = Path(out_dir)
    pos_dir, neg_dir, crop_dir = out / "positives", out / "negatives", out / "negative_crops"
    for d in (pos_dir, neg_dir, crop_dir):
        d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(params.seed)
    plain: list[np.ndarray] = []
    sides: list[float] = []
    diameters: list[float] = []
    n_pos = n_neg = n_crops = 0
    robots: dict[str, list[list[float]]] = {}
    first = last = -1
    stopped = "no frames"
    frames_by_index: dict[int, np.ndarray] = {}

    def remember(items: Iterable[tuple[int, np.ndarray]]) -> Iterator[tuple[int, np.ndarray]]:
        for i, g in items:
            frames_by_index.clear()  # only the current frame is kept
            frames_by_index[i] = g
            yield i, g

    for item in follow(remember(frames), box_px, calibration, params):
        if isinstance(item, str):
            stopped = item
            break
        gray = frames_by_index[item.index]
        side = item.diameter_px / params.marker_fraction
        first = item.index if first < 0 else first
        last = item.index
        sides.append(side)
        diameters.append(item.diameter_px)
        for a in range(max(params.augment, 1)):
            if a == 0:
                c, s, k = item.center_px, side, 0
            else:
                j = side * params.jitter_shift
                c = (item.center_px[0] + rng.uniform(-j, j), item.center_px[1] + rng.uniform(-j, j))
                s = side * (1.0 + rng.uniform(-params.jitter_scale, params.jitter_scale))
                k = int(rng.integers(8))
            win = _dihedral(resample_window(gray, c, s, params.window_px), k)
            if a == 0:
                plain.append(win)
            cv2.imwrite(str(pos_dir / f"f{item.index:06d}_{a}.png"), win)
            n_pos += 1
        for a in range(params.off_centre):
            r = side * rng.uniform(*params.off_centre_range)
            phi = rng.uniform(0.0, 2.0 * math.pi)
            c = (item.center_px[0] + r * math.cos(phi), item.center_px[1] + r * math.sin(phi))
            s = side * (1.0 + rng.uniform(-0.2, 0.25))
            cv2.imwrite(str(crop_dir / f"f{item.index:06d}_{a}.png"), resample_window(gray, c, s, params.window_px))
            n_crops += 1
        if (len(sides) - 1) % max(params.negative_every, 1) == 0:
            name = f"f{item.index:06d}.png"
            cv2.imwrite(str(neg_dir / name), gray)
            robots[name] = [[item.center_px[0], item.center_px[1], side]]
            n_neg += 1
    if not sides:
        raise BadInputError("the log has no frame to start from", hint="check --frame against the log (sanav info)")
    (neg_dir / ROBOTS_FILE).write_text(json.dumps(robots) + "\n")
    cv2.imwrite(str(out / "preview.png"), montage(plain[:200]))
    result = LabelResult(out, first, last, len(sides), stopped, n_pos, n_neg, n_crops, float(np.median(sides)),
                         float(np.median(diameters)))
    info = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(result).items()}
    info.update({"source": source, "box_px": list(box_px), "marker_fraction": params.marker_fraction,
                 "tracker": params.tracker})
    (out / LABEL_FILE).write_text(json.dumps(info, indent=2) + "\n")
    return result


def read_label_info(folder: str | Path) -> dict[str, object] | None:
    """The ``label.json`` of a label output folder (or of the parent of its positives/), if any."""
    for d in (Path(folder), Path(folder).parent):
        f = d / LABEL_FILE
        if f.is_file():
            data = json.loads(f.read_text())
            return data if isinstance(data, dict) else None
    return None
