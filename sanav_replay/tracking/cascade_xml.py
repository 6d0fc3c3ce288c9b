"""Export a trained :class:`~sanav_replay.tracking.boost.Cascade` to OpenCV's cascade XML and back.

The layout is the "new" format written by opencv_traincascade and read by
``cv2.CascadeClassifier``: ``stageType BOOST``, ``featureType HAAR``, ``featureParams``,
``stages/_/weakClassifiers/_/{internalNodes, leafValues}`` and ``features/_/rects``.
A stump is ``internalNodes = "0 -1 <feature> <threshold>"`` (left leaf 0, right leaf 1) and
``leafValues = "<left> <right>"``; OpenCV takes the left leaf when value < threshold.
Numbers are written as the exact decimal of their float32 value, so reading them back
(OpenCV parses double, then casts to float) gives the same bits.

Facts of our own (e.g. the fraction of the window the robot marker fills) go into numeric
``sanav_<name>`` nodes inside ``<cascade>``; OpenCV ignores nodes it does not know.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sanav_replay.errors import BadInputError
from sanav_replay.tracking.boost import Cascade, Stage, Stump
from sanav_replay.tracking.haar import HaarFeatureSet


def _f32(value: float) -> str:
    """Exact decimal of the float32 nearest to value (repr of the float64 holding it)."""
    return repr(float(np.float32(value)))


def cascade_to_xml(cascade: Cascade, stage_params: dict[str, Any] | None = None) -> str:
    """The cascade as OpenCV cascade XML text."""
    win_w, win_h = cascade.window_px
    sp = {"minHitRate": 0.995, "maxFalseAlarm": 0.5, "maxWeakCount": 100}
    sp.update(stage_params or {})
    out: list[str] = ['<?xml version="1.0"?>', "<opencv_storage>", "<cascade>"]
    out += [
        "  <stageType>BOOST</stageType>",
        "  <featureType>HAAR</featureType>",
        f"  <height>{win_h}</height>",
        f"  <width>{win_w}</width>",
        "  <stageParams>",
        "    <boostType>GAB</boostType>",
        f"    <minHitRate>{float(sp['minHitRate'])!r}</minHitRate>",
        f"    <maxFalseAlarm>{float(sp['maxFalseAlarm'])!r}</maxFalseAlarm>",
        "    <weightTrimRate>1.</weightTrimRate>",
        "    <maxDepth>1</maxDepth>",
        f"    <maxWeakCount>{int(sp['maxWeakCount'])}</maxWeakCount></stageParams>",
        "  <featureParams>",
        "    <maxCatCount>0</maxCatCount>",
        "    <featSize>1</featSize>",
        "    <mode>ALL</mode></featureParams>",
    ]
    for key, value in sorted(cascade.metadata.items()):
        if not key.isidentifier():
            raise ValueError(f"metadata key {key!r} is not an identifier")
        out.append(f"  <sanav_{key}>{float(value)!r}</sanav_{key}>")
    out.append(f"  <stageNum>{len(cascade.stages)}</stageNum>")
    out.append("  <stages>")
    for s, stage in enumerate(cascade.stages):
        out += [
            f"    <!-- stage {s} -->",
            "    <_>",
            f"      <maxWeakCount>{len(stage.stumps)}</maxWeakCount>",
            f"      <stageThreshold>{_f32(stage.threshold)}</stageThreshold>",
            "      <weakClassifiers>",
        ]
        for st in stage.stumps:
            out += [
                "        <_>",
                "          <internalNodes>",
                f"            0 -1 {st.feature} {_f32(st.threshold)}</internalNodes>",
                "          <leafValues>",
                f"            {_f32(st.left)} {_f32(st.right)}</leafValues></_>",
            ]
        out.append("      </weakClassifiers></_>")
    out.append("  </stages>")
    out.append("  <features>")
    for rects, weights in zip(cascade.features.rects, cascade.features.weights, strict=True):
        out += ["    <_>", "      <rects>"]
        for (x, y, w, h), wgt in zip(rects, weights, strict=True):
            if wgt == 0.0:
                continue
            out += ["        <_>", f"          {x} {y} {w} {h} {_f32(wgt)}</_>"]
        out += ["      </rects>", "      <tilted>0</tilted></_>"]
    out.append("  </features></cascade>")
    out.append("</opencv_storage>")
    return "\n".join(out) + "\n"


def cascade_from_xml(text: str) -> Cascade:
    """Parse cascade XML (HAAR stumps, as written by :func:`cascade_to_xml` or traincascade)."""
    try:
        root = ET.fromstring(text)
        node = root.find("cascade")
        if node is None:
            raise ValueError("no <cascade> node")
        if (node.findtext("featureType") or "").strip() != "HAAR":
            raise ValueError("featureType is not HAAR")
        win = (int(node.findtext("width", "0")), int(node.findtext("height", "0")))
        metadata = {
            child.tag[len("sanav_"):]: float((child.text or "").strip())
            for child in node if child.tag.startswith("sanav_")
        }
        stages: list[Stage] = []
        for stage_node in node.findall("stages/_"):
            stumps = []
            for weak in stage_node.findall("weakClassifiers/_"):
                nodes = (weak.findtext("internalNodes") or "").split()
                leaves = (weak.findtext("leafValues") or "").split()
                if len(nodes) != 4 or len(leaves) != 2:
                    raise ValueError("only depth-1 stumps (4 internalNodes, 2 leafValues) are supported")
                stumps.append(Stump(int(nodes[2]), float(np.float32(nodes[3])),
                                    float(np.float32(leaves[0])), float(np.float32(leaves[1]))))
            stages.append(Stage(tuple(stumps), float(np.float32(stage_node.findtext("stageThreshold", "0")))))
        feats = node.findall("features/_")
        rects = np.zeros((len(feats), 3, 4), dtype=np.int32)
        weights = np.zeros((len(feats), 3), dtype=np.float32)
        for i, feat in enumerate(feats):
            if int((feat.findtext("tilted") or "0").strip()) != 0:
                raise ValueError("tilted features are not supported")
            for r, rect in enumerate(feat.findall("rects/_")):
                vals = (rect.text or "").split()
                rects[i, r] = [int(v) for v in vals[:4]]
                weights[i, r] = np.float32(vals[4])
    except (ET.ParseError, ValueError, IndexError) as exc:
        raise BadInputError(f"cascade XML is not a Haar stump cascade ({exc})",
                            hint="give a cascade written by sanav train-detector") from None
    return Cascade(HaarFeatureSet(rects, weights, win), tuple(stages), metadata)


def load_cv_cascade(text: str) -> cv2.CascadeClassifier:
    """A ``cv2.CascadeClassifier`` from cascade XML text (no temporary file)."""
    classifier = cv2.CascadeClassifier()
    try:
        storage = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        ok = classifier.read(storage.getFirstTopLevelNode())
        storage.release()
    except (cv2.error, SystemError):  # text that is not XML/YAML at all: SystemError from the binding
        ok = False
    if not ok or classifier.empty():
        raise BadInputError("OpenCV could not load the cascade XML",
                            hint="check that the file is an OpenCV Haar cascade")
    return classifier


def write_cascade_xml(path: str | Path, cascade: Cascade, stage_params: dict[str, Any] | None = None) -> None:
    Path(path).write_text(cascade_to_xml(cascade, stage_params))
