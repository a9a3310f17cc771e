"""Export to glb / trimesh and the stats command."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from gleam_ms.scene_builders import stats  # noqa: E402
from gleam_ms.scene_builders.export import export_glb, geometry_to_trimesh  # noqa: E402
from gleam_ms.scene_builders.procedural import generate_apartment  # noqa: E402


def test_geometry_to_trimesh_and_glb(tmp_path):
    g = generate_apartment("5-room", 3)
    full = geometry_to_trimesh(g)
    no_ceiling = geometry_to_trimesh(g, include_ceiling=False)
    n_ceiling = g.box_kinds.count("ceiling")
    assert len(full.faces) == 12 * len(g.boxes) and len(no_ceiling.faces) == 12 * (len(g.boxes) - n_ceiling)
    assert np.allclose(full.bounds, g.bounds, atol=1e-5)
    assert full.volume > 0  # outward normals: every box is a positively oriented closed shell
    p = export_glb(g, tmp_path / "x.glb")
    back = trimesh.load(str(p), force="mesh")
    assert len(back.faces) == len(no_ceiling.faces)


def test_stats_cli(tmp_path, capsys):
    assert stats.main(["procthor-4-room:test:2,procthor-12-room:train:1", "--png", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "procthor-4-room" in out and "procthor-12-room" in out and "NS mean" in out and "10 rooms" in out
    assert len(list(tmp_path.glob("procthor-*.png"))) == 7
    rows = stats.split_stats("procthor-4-room:train:2")
    assert len(rows) == 2 and all(r["rooms"] == 4 and 20 < r["navigable_m2"] < r["floor_m2"] for r in rows)
