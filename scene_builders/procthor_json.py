"""ProcTHOR house JSON (ProcTHOR-10K format) -> :class:`~gleam_ms.core.scene.SceneGeometry` boxes.

Frames: ProcTHOR/Unity is Y up with the floor plan in (x, z). We map Unity ``(x, y, z)`` to ours ``(x, z, y)``
(floor plan x -> x, z -> y, height y -> z), then centre xy on the footprint; the floor stays at z = 0. (The map
mirrors the plan, which is harmless for geometry: every box stays axis aligned.)

* **Rooms** ``floorPolygon`` (rectilinear) -> floor slabs (top at z = 0) and ceiling slabs (at the walls' height),
  decomposed into rectangles.
* **Walls** ``polygon`` (4 corners of a zero-thickness wall) -> one box of ``wall_thickness_m`` centred on the
  segment; the two sides of an interior wall (one per room) are merged. Non-axis-aligned walls get their bounding
  box.
* **Doors** (and, with ``cut_windows``, windows) cut holes: ``holePolygon`` (two corners: distance along ``wall0``
  from its first polygon point, height) or the older ``boundingBox`` ``{min, max}``. The wall is split into the
  parts left, right, below and above the hole.
* **Objects** ``assetId``, ``position`` (the asset's bounding-box centre, Unity frame), ``rotation.y`` (degrees) ->
  axis-aligned boxes of the asset's bounding box; a rotation that is not a multiple of 90 degrees gets the bounding
  box of the rotated footprint. Sizes come from ``asset_sizes`` or from the optional ``procthor`` package's
  ``databases/asset-database.json`` (``pip install gleam-ms[procthor]``; read as a file, procthor is not imported).
  ``children`` (objects on receptacles) are included; ``objects="skip"`` leaves furniture out.
"""

from __future__ import annotations

import importlib.util
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Optional, Union

import numpy as np

from gleam_ms.core.file_digest import file_sha256
from gleam_ms.core.scene import SceneGeometry

__all__ = ["load_procthor_json", "house_to_geometry", "procthor_asset_sizes", "ProcthorAssetsUnavailable"]


class ProcthorAssetsUnavailable(ImportError):
    pass


@lru_cache(maxsize=1)
def procthor_asset_sizes() -> dict:
    """assetId -> (sx, sy, sz) bounding-box size (Unity frame, metres) from procthor's asset database."""
    spec = importlib.util.find_spec("procthor")
    if spec is None or not spec.submodule_search_locations:
        raise ProcthorAssetsUnavailable(
            "furniture sizes of a ProcTHOR house come from the procthor asset database, but the 'procthor' package "
            "is not installed. Fix: pip install 'gleam-ms[procthor]', or pass asset_sizes={assetId: (x, y, z)}, or "
            "objects='skip' to import walls, floors and ceilings only")
    for loc in spec.submodule_search_locations:
        p = Path(loc) / "databases" / "asset-database.json"
        if p.exists():
            db = json.loads(p.read_text())
            out = {}
            for assets in db.values():
                for a in assets:
                    bb = a.get("boundingBox") or {}
                    out[str(a["assetId"])] = (float(bb.get("x", 0.3)), float(bb.get("y", 0.3)), float(bb.get("z", 0.3)))
            return out
    raise ProcthorAssetsUnavailable("the installed 'procthor' package has no databases/asset-database.json; "
                                    "reinstall it (pip install --force-reinstall procthor) or pass asset_sizes=")


def _xz(p) -> tuple[float, float]:
    return float(p["x"]), float(p["z"])


def _rects_of_polygon(poly: list[tuple[float, float]]) -> list[tuple[float, float, float, float]]:
    """Rectilinear polygon -> rectangles (x0, y0, x1, y1) on the grid of its vertex coordinates."""
    xs = sorted({p[0] for p in poly})
    ys = sorted({p[1] for p in poly})
    P = np.array(poly, np.float64)
    cx = (np.array(xs[:-1]) + np.array(xs[1:])) / 2
    cy = (np.array(ys[:-1]) + np.array(ys[1:])) / 2
    X, Y = np.meshgrid(cx, cy, indexing="ij")
    inside = np.zeros(X.shape, bool)
    n = len(P)
    for k in range(n):  # even-odd rule
        (x1, y1), (x2, y2) = P[k], P[(k + 1) % n]
        cond = (y1 > Y) != (y2 > Y)
        xint = x1 + (Y - y1) * (x2 - x1) / np.where(y2 != y1, y2 - y1, 1.0)
        inside ^= cond & (X < xint)
    from gleam_ms.scene_builders.procedural import _rects_of_mask

    return [(xs[i0], ys[j0], xs[i1], ys[j1]) for (i0, i1, j0, j1) in _rects_of_mask(inside)]


def _hole_of(item: dict):
    hp = item.get("holePolygon")
    if hp and len(hp) >= 2:
        (a, b) = hp[0], hp[1]
        return min(a["x"], b["x"]), max(a["x"], b["x"]), min(a["y"], b["y"]), max(a["y"], b["y"])
    bb = item.get("boundingBox")
    if bb and "min" in bb and "max" in bb:
        return (min(bb["min"]["x"], bb["max"]["x"]), max(bb["min"]["x"], bb["max"]["x"]),
                min(bb["min"]["y"], bb["max"]["y"]), max(bb["min"]["y"], bb["max"]["y"]))
    return None


def house_to_geometry(house: dict, name: str = "procthor-house", wall_thickness_m: float = 0.1,
                      slab_thickness_m: float = 0.05, objects: str = "boxes", asset_sizes: Optional[dict] = None,
                      cut_windows: bool = False) -> SceneGeometry:
    if not isinstance(house, dict) or "walls" not in house or "rooms" not in house:
        raise ValueError(f"{name}: not a ProcTHOR house JSON (needs 'rooms' and 'walls')")
    t = float(wall_thickness_m)
    # walls: id -> (start xy, end xy, z0, z1)
    walls = {}
    for w in house["walls"]:
        poly = w.get("polygon") or []
        if len(poly) < 2:
            continue
        s = _xz(poly[0])
        e = max((_xz(p) for p in poly), key=lambda q: (q[0] - s[0]) ** 2 + (q[1] - s[1]) ** 2)
        ys = [float(p["y"]) for p in poly]
        if math.dist(s, e) < 1e-6:
            continue
        walls[w["id"]] = (s, e, min(ys), max(ys))
    if not walls:
        raise ValueError(f"{name}: the house has no usable walls")
    height = max(v[3] for v in walls.values())
    # merge the two sides of interior walls: key = rounded unordered segment
    def seg_key(s, e):
        a, b = (round(s[0], 3), round(s[1], 3)), (round(e[0], 3), round(e[1], 3))
        return (a, b) if a <= b else (b, a)

    merged: dict = {}
    for wid, (s, e, z0, z1) in walls.items():
        k = seg_key(s, e)
        if k not in merged:
            merged[k] = {"s": np.array(k[0]), "e": np.array(k[1]), "z0": z0, "z1": z1, "holes": []}
        else:
            merged[k]["z1"] = max(merged[k]["z1"], z1)
    openings = [("door", d) for d in house.get("doors", [])]
    if cut_windows:
        openings += [("window", w) for w in house.get("windows", [])]
    for kind, it in openings:
        hole = _hole_of(it)
        wid = it.get("wall0") or it.get("wall1")
        if hole is None or wid not in walls:
            continue
        s, e, _, _ = walls[wid]
        k = seg_key(s, e)
        m = merged[k]
        L = math.dist(s, e)
        u = (np.array(e) - np.array(s)) / L
        # hole ends in world, then as distances from the merged wall's start
        p0 = np.array(s) + u * hole[0]
        p1 = np.array(s) + u * hole[1]
        d0, d1 = sorted([float(np.linalg.norm(p0 - m["s"])), float(np.linalg.norm(p1 - m["s"]))])
        m["holes"].append((d0, d1, hole[2], hole[3]))

    boxes, kinds = [], []

    def add(x0, x1, y0, y1, z0, z1, kind):
        if x1 - x0 > 1e-6 and y1 - y0 > 1e-6 and z1 - z0 > 1e-6:
            boxes.append(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2))
            kinds.append(kind)

    for k in sorted(merged):
        m = merged[k]
        s, e = m["s"], m["e"]
        L = float(np.linalg.norm(e - s))
        u = (e - s) / L
        pieces = []  # (a0, a1, z0, z1) along the wall
        a = -t / 2
        for (d0, d1, h0, h1) in sorted(m["holes"]):
            pieces.append((a, d0, m["z0"], m["z1"]))
            pieces.append((d0, d1, m["z0"], h0))
            pieces.append((d0, d1, h1, m["z1"]))
            a = max(a, d1)
        pieces.append((a, L + t / 2, m["z0"], m["z1"]))
        for (a0, a1, z0, z1) in pieces:
            if a1 - a0 <= 1e-6:
                continue
            q0, q1 = s + u * a0, s + u * a1
            nrm = np.array([-u[1], u[0]]) * t / 2
            corners = np.array([q0 + nrm, q0 - nrm, q1 + nrm, q1 - nrm])
            lo, hi = corners.min(0), corners.max(0)
            add(lo[0], hi[0], lo[1], hi[1], z0, z1, "wall")
    footprint = []
    for r in house["rooms"]:
        poly = [_xz(p) for p in r.get("floorPolygon", [])]
        if len(poly) < 3:
            continue
        for (x0, y0, x1, y1) in _rects_of_polygon(poly):
            footprint.append([x0, y0, x1, y1])
            add(x0, x1, y0, y1, -slab_thickness_m, 0.0, "floor")
            add(x0, x1, y0, y1, height, height + slab_thickness_m, "ceiling")
    if not footprint:
        raise ValueError(f"{name}: no room has a usable floorPolygon")
    n_obj = 0
    if objects not in ("boxes", "skip"):
        raise ValueError(f"objects must be 'boxes' or 'skip', got {objects!r}")
    if objects == "boxes":
        todo = list(house.get("objects", []))
        sizes = asset_sizes
        while todo:
            o = todo.pop(0)
            todo.extend(o.get("children", []) or [])
            aid = o.get("assetId")
            if aid is None or "position" not in o:
                continue
            if sizes is None or aid not in sizes:
                if sizes is None and asset_sizes is None:
                    sizes = procthor_asset_sizes()
                if aid not in sizes:
                    raise KeyError(f"{name}: asset {aid!r} has no bounding box (not in the asset database or "
                                   f"asset_sizes)")
            sx, sy, sz = sizes[aid]
            yaw = math.radians(float((o.get("rotation") or {}).get("y", 0.0)))
            c, s_ = abs(math.cos(yaw)), abs(math.sin(yaw))
            hx = (c * sx + s_ * sz) / 2
            hz = (s_ * sx + c * sz) / 2
            p = o["position"]
            px, py, pz = float(p["x"]), float(p["y"]), float(p["z"])
            add(px - hx, px + hx, pz - hz, pz + hz, max(0.0, py - sy / 2), py + sy / 2, "furniture")
            n_obj += 1
    arr = np.asarray(boxes, np.float64)
    fp = np.asarray(footprint, np.float64)
    off = np.array([(fp[:, 0].min() + fp[:, 2].max()) / 2, (fp[:, 1].min() + fp[:, 3].max()) / 2])
    arr[:, :2] -= off
    fp[:, [0, 2]] -= off[0]
    fp[:, [1, 3]] -= off[1]
    arr = arr.astype(np.float32)
    lo = (arr[:, :3] - arr[:, 3:]).min(0)
    hi = (arr[:, :3] + arr[:, 3:]).max(0)
    meta = {"source": "procthor_json", "num_rooms": len(house["rooms"]),
            "room_types": [r.get("roomType", "?") for r in house["rooms"]], "ceiling_height_m": float(height),
            "footprint_rects": fp.tolist(), "num_objects": n_obj, "num_doors": len(house.get("doors", []))}
    return SceneGeometry(name=name, boxes=arr, box_kinds=kinds, bounds=np.stack([lo, hi]).astype(np.float32),
                         metadata=meta)


def load_procthor_json(path: Union[str, Path], name: Optional[str] = None, **kwargs) -> SceneGeometry:
    """Read a house JSON file (one house; a ``.json`` holding a list takes ``index=`` , default 0)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: file not found")
    index = int(kwargs.pop("index", 0))
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e}). Fix: pass a ProcTHOR house JSON file") from e
    if isinstance(data, list):
        data = data[index]
    digest = file_sha256(path)[:8]
    stem = name or path.stem
    return house_to_geometry(data, name=f"{stem}-{digest}", **kwargs)
