"""The 3D episode log: ``examples/record_video.py --rerun out.rrd`` writes a file Rerun's own reader reads back."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rerun_chunk = pytest.importorskip("rerun.chunk", reason="the optional extra gleam-ms[rerun] is not installed")

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.render

ENTITIES = {"/world/trajectory", "/world/agent", "/world/surface/target", "/world/surface/observed",
            "/maps/global", "/maps/ego", "/coverage/2d", "/coverage/3d", "/reward",
            *(f"/world/cameras/depth_cam_{i}/depth" for i in range(4))}


def _scalars(store, entity: str) -> list[float]:
    values = []
    for chunk in store.stream().to_chunks():
        if str(chunk.entity_path) == entity:
            batch = chunk.to_record_batch()
            column = next(c for c in batch.schema.names if c.endswith("Scalars:scalars"))
            values += [float(np.asarray(v).reshape(-1)[0]) for v in batch.column(column).to_pylist()]
    return values


def test_record_video_writes_a_rerun_log_read_back_by_rerun(tmp_path):
    out = tmp_path / "video"
    result = subprocess.run([sys.executable, str(REPO / "examples" / "record_video.py"), "--policy", "fbe",
                             "--scenes", "procthor-4-room:test:1", "--steps", "3", "--camera-size", "32", "--size", "128",
                             "--no-trajectory", "--out", str(out), "--rerun", str(out / "episode.rrd")],
                            cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    store = rerun_chunk.RrdReader(out / "episode.rrd").stream().collect()
    logged = {str(p) for p in store.schema().entity_paths()}
    assert ENTITIES <= logged, f"missing {sorted(ENTITIES - logged)}"
    curve = json.loads((out / "summary.json").read_text())["episodes"][0]["coverage_curve"]
    assert np.allclose(_scalars(store, "/coverage/2d"), curve, atol=1e-6)  # one value per keyframe, the start first
