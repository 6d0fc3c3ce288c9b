"""Detected obstacles take the scenario's ids."""

from __future__ import annotations

import math

from sanav_replay.world import Obstacle, ids_from_truth, load_scenario


def test_detections_take_the_true_ids_nearest_first() -> None:
    truth = load_scenario("case2").obstacles
    # detections in another order, slightly off, plus one spurious blob far from everything
    detected = tuple(Obstacle(10 + k, (o.center_xy_m[0] + 0.02, o.center_xy_m[1] - 0.015),
                              (o.size_xy_m[0] * 0.97, o.size_xy_m[1] * 1.02), o.angle_rad + math.radians(2))
                     for k, o in enumerate(reversed(truth)))
    spurious = Obstacle(99, (0.1, 0.1), (0.05, 0.05))
    out = ids_from_truth(detected + (spurious,), truth)
    assert [o.id for o in out] == [o.id for o in reversed(truth)] + [max(o.id for o in truth) + 1]
    assert all(a.center_xy_m == b.center_xy_m for a, b in zip(out, detected + (spurious,), strict=True))


def test_one_true_obstacle_is_given_to_one_detection_only() -> None:
    truth = (Obstacle(7, (1.0, 1.0), (0.4, 0.4)),)
    halves = (Obstacle(1, (0.95, 1.0), (0.2, 0.4)), Obstacle(2, (1.1, 1.0), (0.2, 0.4)))
    assert [o.id for o in ids_from_truth(halves, truth)] == [7, 8]  # the nearer half keeps 7
    assert ids_from_truth(halves, None) == halves
