"""Viola-Jones robot detection through ``cv2.CascadeClassifier`` in a region, at a known scale.

The cascade window frames the robot so that its marker disc fills ``marker_fraction`` of the
window side (a fact of the trained cascade, stored in its XML as ``sanav_marker_fraction``).
Given the expected marker diameter in pixels at the search position (from the calibration),
only window sides ``diameter / marker_fraction * (1 -+ vj_size_tolerance)`` are scanned, and
only inside a square crop of ``vj_search_crop_px`` around the predicted position when there is
one — a full frame at all scales costs ~50x more. Boxes are reported as the marker disc's
box (x, y, w, h) in raw image pixels, the same convention as ``OverheadCamera.robot_box_px``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from sanav_replay.config import TrackerParams
from sanav_replay.errors import BadInputError
from sanav_replay.tracking.cascade_xml import cascade_from_xml, load_cv_cascade
from sanav_replay.vision.jpeg import GrayImage, pixels, whole

SHIPPED_CASCADE = "robot_cascade.xml"
SHIPPED_RECIPE = "robot_cascade_recipe.json"
CASCADE_HINT = "train one with `sanav train-detector` or leave tracker.cascade empty (the shipped cascade)"


def shipped_cascade_text() -> str:
    """The cascade XML shipped in ``sanav_replay/data``."""
    return (resources.files("sanav_replay") / "data" / SHIPPED_CASCADE).read_text()


@dataclass(frozen=True)
class Detection:
    bbox_px: tuple[int, int, int, int]
    """Marker disc box (x, y, w, h), raw pixels."""
    score: float
    """Number of raw cascade windows merged into this detection (OpenCV's neighbours)."""
    center_px: tuple[float, float]
    """Centre of the merged window (sub-pixel), raw pixels; the robot centre estimate."""


class RobotDetector:
    """Runs the trained cascade; stateless apart from the loaded classifier."""

    def __init__(self, cascade_xml: str, params: TrackerParams) -> None:
        self.params = params
        self.classifier = load_cv_cascade(cascade_xml)
        meta = cascade_from_xml(cascade_xml)
        self.window_px = meta.window_px
        self.marker_fraction = float(meta.metadata.get("marker_fraction", 0.8))

    @classmethod
    def from_params(cls, params: TrackerParams) -> RobotDetector:
        """The cascade named by ``params.cascade`` (empty: the shipped one)."""
        if params.cascade:
            path = Path(params.cascade)
            if not path.is_file():
                raise BadInputError(f"cascade {path} does not exist", hint=CASCADE_HINT)
            try:
                return cls(path.read_text(), params)
            except UnicodeDecodeError:
                raise BadInputError(f"cascade {path} is not a text (XML) file", hint=CASCADE_HINT) from None
            except OSError as err:
                raise BadInputError(f"cascade {path} cannot be read: {err.strerror}", hint=CASCADE_HINT) from None
            except BadInputError as err:
                raise BadInputError(f"cascade {path}: {err.what}", hint=CASCADE_HINT) from None
        return cls(shipped_cascade_text(), params)

    def window_range_px(self, marker_diameter_px: float) -> tuple[int, int]:
        """(min, max) window side in pixels scanned for a marker of this diameter."""
        side = marker_diameter_px / self.marker_fraction
        tol = self.params.vj_size_tolerance
        return int(np.floor(side * (1.0 - tol))), int(np.ceil(side * (1.0 + tol)))

    def detect(
        self,
        gray: GrayImage,
        marker_diameter_px: float,
        center_px: tuple[float, float] | None = None,
        crop_px: int | None = None,
    ) -> tuple[Detection, ...]:
        """Detections, best first (most neighbours, then closest to ``center_px``).

        ``gray`` (H, W) uint8. With ``center_px`` only a square crop of side ``crop_px``
        (default ``vj_search_crop_px``) around it is searched.
        """
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f"detect expects a (H, W) uint8 gray image, got {gray.shape} {gray.dtype}")
        lo, hi = self.window_range_px(marker_diameter_px)
        x0 = y0 = 0
        if center_px is None:
            roi = whole(gray)
        else:
            side = int(crop_px or self.params.vj_search_crop_px)
            side = max(side, hi + 4)
            x0 = int(np.clip(round(center_px[0] - side / 2), 0, max(gray.shape[1] - side, 0)))
            y0 = int(np.clip(round(center_px[1] - side / 2), 0, max(gray.shape[0] - side, 0)))
            roi = pixels(gray, x0, y0, x0 + side, y0 + side)
        if roi.shape[0] <= lo or roi.shape[1] <= lo:
            return ()
        rects, neighbours = self.classifier.detectMultiScale2(
            roi, scaleFactor=self.params.vj_scale_factor, minNeighbors=self.params.vj_min_neighbors,
            minSize=(lo, lo), maxSize=(hi, hi),
        )
        out = []
        f = self.marker_fraction
        for (x, y, w, h), n in zip(np.asarray(rects).reshape(-1, 4), np.asarray(neighbours).reshape(-1), strict=True):
            # OpenCV's rect is the scaled window scaled back; with the pixel-centre convention of
            # cv2.resize the window's centre is at x + w/2 - 0.5 (training used the same framing)
            cx, cy = x0 + x + w / 2.0 - 0.5, y0 + y + h / 2.0 - 0.5
            dw, dh = w * f, h * f
            box = (int(round(cx - dw / 2)), int(round(cy - dh / 2)), int(round(dw)), int(round(dh)))
            out.append(Detection(box, float(n), (float(cx), float(cy))))
        ref = center_px if center_px is not None else (gray.shape[1] / 2.0, gray.shape[0] / 2.0)
        out.sort(key=lambda d: (-d.score, (d.center_px[0] - ref[0]) ** 2 + (d.center_px[1] - ref[1]) ** 2,
                                d.bbox_px))
        # one robot: drop detections centred within half a marker of a better one
        kept: list[Detection] = []
        for d in out:
            if all(np.hypot(d.center_px[0] - k.center_px[0], d.center_px[1] - k.center_px[1])
                   > 0.5 * marker_diameter_px for k in kept):
                kept.append(d)
        return tuple(kept)


@dataclass(frozen=True)
class DetectionQuality:
    frames_with_robot: int
    frames_without_robot: int
    detected_frames: int
    false_positives: int
    detection_rate: float
    """Frames whose best detection matches the robot / frames with the robot."""
    false_positives_per_100_frames: float
    """Detections not matching a robot, per 100 frames (all frames)."""
    mean_center_error_px: float = float("nan")
    """Mean distance of the matching best detection's centre from the true centre, px."""


def detection_matches(det: Detection, true_center_px: tuple[float, float], marker_diameter_px: float,
                      tolerance: float = 0.25) -> bool:
    """A detection is the robot when its centre is within ``tolerance`` x marker diameter of the
    true centre and its size within ``tolerance`` of the marker diameter."""
    d = np.hypot(det.center_px[0] - true_center_px[0], det.center_px[1] - true_center_px[1])
    size = (det.bbox_px[2] + det.bbox_px[3]) / 2.0
    return bool(d <= tolerance * marker_diameter_px and abs(size / marker_diameter_px - 1.0) <= tolerance)


def evaluate_detector(
    detector: RobotDetector,
    frames: list[np.ndarray],
    true_centers_px: list[tuple[float, float] | None],
    marker_diameters_px: list[float],
    search_centers_px: list[tuple[float, float] | None] | None = None,
) -> DetectionQuality:
    """Detection rate and false positives over gray frames with known robot centres (None: absent)."""
    with_robot = detected = fps = 0
    errors: list[float] = []
    for k, (gray, truth, diam) in enumerate(zip(frames, true_centers_px, marker_diameters_px, strict=True)):
        centre = search_centers_px[k] if search_centers_px is not None else None
        dets = detector.detect(gray, diam, center_px=centre)
        if truth is None:
            fps += len(dets)
            continue
        with_robot += 1
        matched = [detection_matches(d, truth, diam) for d in dets]
        if dets and matched[0]:
            detected += 1
            errors.append(float(np.hypot(dets[0].center_px[0] - truth[0], dets[0].center_px[1] - truth[1])))
        fps += sum(1 for m in matched if not m)
    n = len(frames)
    return DetectionQuality(with_robot, n - with_robot, detected, fps,
                            detected / max(with_robot, 1), 100.0 * fps / max(n, 1),
                            float(np.mean(errors)) if errors else float("nan"))
