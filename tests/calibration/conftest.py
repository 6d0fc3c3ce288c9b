"""Fixtures of the calibration tests (helpers in tests/calibration/boards.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.calibration.boards import OPENCV_VIEWS


@pytest.fixture(scope="session")
def opencv_views() -> list[np.ndarray]:
    """OpenCV's sample views left01..left11 (9x6 inner corners, 640x480)."""
    return [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in OPENCV_VIEWS]
