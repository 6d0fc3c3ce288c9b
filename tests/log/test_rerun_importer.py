"""Rerun's own MCAP importer reads our logs: the images decode (the schemas carry
builtin_interfaces/Time), and the grids and poses come through as Rerun types."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "case1_trial1.mcap"


def test_rerun_mcap_importer_decodes_images_grids_and_poses() -> None:
    import rerun.chunk as rc

    rows: dict[str, int] = defaultdict(int)
    columns: dict[str, set[str]] = defaultdict(set)
    for chunk in rc.McapReader(SAMPLE).stream():
        path = str(chunk.entity_path)
        rows[path] += chunk.num_rows
        columns[path].update(f.name for f in chunk.to_record_batch().schema)
    assert "EncodedImage:blob" in columns["/camera/image/compressed"]
    assert rows["/camera/image/compressed"] > 50
    assert "GridMap:data" in columns["/map/grid"]
    assert "InstancePoses3D:translations" in columns["/ground_truth/pose"]
