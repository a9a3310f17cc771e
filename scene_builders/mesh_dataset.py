"""Mesh scenes: load any mesh file trimesh reads, preprocess it once into the package's frame, cache it.

Preprocessing (``preprocess_mesh``), the GLEAM-Bench convention plus what the reference script assumed:

1. **Up axis** -> +Z. ``up_axis="auto"`` picks the axis along which the most surface area faces (floors and
   ceilings are the largest horizontal surfaces of an indoor scene), with a bonus for the smallest extent; the sign
   is assumed positive (pass ``"-y"`` etc. for upside-down files). glTF/GLB files are Y-up by specification, and
   trimesh already converts their scene graph as stored, so ``auto`` usually finds Y for them.
2. **Units** -> metres. ``units="auto"`` tries m, cm, mm, inch and feet in that order and takes the first for which
   the scene height lies in 1.8-15 m (a storey or a few). ``units`` may also be a number (metres per unit).
3. **Floor at z = 0** (lowest vertex), **xy centred** on the vertex bounding box.
4. **Ceiling split** (``split_ceiling=True``): the ceiling height is estimated as the area-weighted 10th
   percentile of the heights of down-facing faces above flight height + 0.5 m; faces lying entirely at or above it
   (ceiling underside, slab, roof) go to a separate ceiling mesh, so bird's-eye renders can hide it. Both meshes
   together are the scene; the ground truth always uses both.

The preprocessed meshes are written to ``<cache>/meshes/<name>-<hash>.ply`` (binary PLY), the hash covering the
source file's bytes and the options: SAPIEN caches meshes by file name, so a changed source gets a new name.

Bad input raises :class:`MeshSceneError` (a ``ValueError``) naming the file and the fix. In a folder, a bad scene is
reported as a warning and skipped (:func:`load_mesh_folder`).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Optional, Union

import numpy as np

from gleam_ms.core.atomic import atomic_path
from gleam_ms.core.file_digest import file_sha256
from gleam_ms.core.scene import SceneGeometry

__all__ = [
    "MeshSceneError",
    "PREPROCESS_VERSION",
    "detect_units",
    "detect_up_axis",
    "load_mesh_folder",
    "load_mesh_geometry",
    "preprocess_mesh",
    "up_rotation",
]

PREPROCESS_VERSION = 1
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "ft": 0.3048}
PLAUSIBLE_HEIGHT_M = (1.8, 15.0)
PLAUSIBLE_SPAN_M = 500.0


class MeshSceneError(ValueError):
    """A mesh scene that cannot be used; the message names the file and the fix."""


def _err(path, problem: str, fix: str) -> MeshSceneError:
    return MeshSceneError(f"{path}: {problem}. Fix: {fix}")


def up_rotation(up_axis: str) -> np.ndarray:
    """3x3 rotation taking the given up axis (x, y, z, optionally with '-') to +Z (right-handed)."""
    a = up_axis.strip().lower()
    table = {
        "z": np.eye(3),
        "-z": np.diag([1.0, -1.0, -1.0]),
        "y": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),  # (x, y, z) -> (x, -z, y)
        "-y": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
        "x": np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]]),  # (x, y, z) -> (-z, y, x)
        "-x": np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]),
    }
    if a not in table:
        raise ValueError(f"up_axis must be one of auto, {', '.join(table)}; got {up_axis!r}")
    return table[a]


def detect_up_axis(vertices: np.ndarray, faces: np.ndarray) -> str:
    """'x', 'y' or 'z': the axis most surface area faces along, with a bonus for the smallest extent."""
    v = np.asarray(vertices, np.float64)
    tri = v[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    tot = area.sum()
    if tot <= 0:
        return "z"
    nn = n / np.maximum(2 * area[:, None], 1e-30)
    frac = np.array([(area * (np.abs(nn[:, a]) > 0.9)).sum() / tot for a in range(3)])
    ext = v.max(0) - v.min(0)
    score = frac + 0.25 * (ext == ext.min())
    return "xyz"[int(np.argmax(score))]


def detect_units(height: float, span: float) -> Optional[str]:
    """The first of m, cm, mm, inch, ft under which ``height`` is a plausible scene height (None if none)."""
    for unit, s in UNIT_SCALES.items():
        if PLAUSIBLE_HEIGHT_M[0] <= height * s <= PLAUSIBLE_HEIGHT_M[1] and span * s <= PLAUSIBLE_SPAN_M:
            return unit
    return None


def _load_trimesh(path: Path):
    import trimesh

    if not path.exists():
        raise _err(path, "file not found", "check the path (relative paths are relative to the working directory)")
    if not path.is_file():
        raise _err(path, "not a file", "pass a mesh file or a folder spec")
    if path.stat().st_size == 0:
        raise _err(path, "the file is empty", "re-export the scene")
    try:
        m = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - every loader error becomes one clear message
        hint = "install pycollada (pip install pycollada) or convert to .glb/.obj" if path.suffix.lower() == ".dae" \
            else "check the file is a valid mesh, or convert it to .obj / .ply / .glb"
        raise _err(path, f"cannot be read by trimesh ({type(e).__name__}: {e})", hint) from e
    if not isinstance(m, trimesh.Trimesh):
        raise _err(path, f"holds no triangle mesh (got {type(m).__name__}, e.g. a point cloud or lines)",
                   "export the scene's surfaces as triangles")
    if len(m.faces) == 0 or len(m.vertices) == 0:
        raise _err(path, "has no triangles", "export the scene's surfaces as a triangle mesh (not points or lines)")
    V = np.asarray(m.vertices, np.float64)
    if not np.isfinite(V).all():
        raise _err(path, "has non-finite vertex coordinates (NaN/inf)", "clean the mesh before exporting")
    return m


def preprocess_mesh(mesh, up_axis: str = "auto", units: Union[str, float] = "auto", source: str = "<mesh>"):
    """Apply up-axis, unit, floor and centring conversion to a ``trimesh.Trimesh`` (copy). Returns
    ``(mesh, info)`` with info keys up_axis, units, scale, translation."""
    import trimesh

    V = np.asarray(mesh.vertices, np.float64)
    F = np.asarray(mesh.faces, np.int64)
    axis = detect_up_axis(V, F) if up_axis == "auto" else up_axis
    R = up_rotation(axis)
    V = V @ R.T
    ext = V.max(0) - V.min(0)
    if isinstance(units, (int, float)):
        scale, unit_name = float(units), f"{float(units)} m/unit"
    elif units == "auto":
        unit_name = detect_units(float(ext[2]), float(ext[:2].max()))
        if unit_name is None:
            raise _err(source, f"absurd scale: height {ext[2]:.4g} and span {ext[:2].max():.4g} (file units, "
                               f"up axis {axis}) match no unit of {list(UNIT_SCALES)}",
                       "pass units='m'|'cm'|'mm'|'inch'|'ft' or a number (metres per unit), and/or up_axis")
        scale = UNIT_SCALES[unit_name]
    else:
        if units not in UNIT_SCALES:
            raise ValueError(f"units must be 'auto', a number or one of {list(UNIT_SCALES)}; got {units!r}")
        scale, unit_name = UNIT_SCALES[units], units
    V = V * scale
    lo, hi = V.min(0), V.max(0)
    t = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    V = V + t
    h = float(hi[2] - lo[2])
    if not (0.5 <= h <= 100.0) or float((hi - lo)[:2].max()) > 2000:
        raise _err(source, f"absurd scale after conversion: {hi - lo} m (up axis {axis}, units {unit_name})",
                   "pass units= and up_axis= explicitly")
    out = trimesh.Trimesh(V, F, process=False)
    try:  # keep per-vertex / per-face colours where present
        if mesh.visual.kind == "vertex":
            out.visual.vertex_colors = mesh.visual.vertex_colors
        elif mesh.visual.kind == "face":
            out.visual.face_colors = mesh.visual.face_colors
    except Exception:  # noqa: BLE001
        pass
    return out, {"up_axis": axis, "units": unit_name, "scale": scale, "translation": t.tolist()}


def split_ceiling(mesh, flight_height_m: float = 1.5):
    """(main, ceiling or None, ceiling_z or None): see the module doc."""
    V = np.asarray(mesh.vertices)
    F = np.asarray(mesh.faces)
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    nz = n[:, 2] / np.maximum(2 * area, 1e-30)
    zc = tri[:, :, 2].mean(1)
    down = (nz < -0.9) & (zc > flight_height_m + 0.5) & (area > 0)
    if not down.any() or area[down].sum() < 1.0:
        return mesh, None, None
    order = np.argsort(zc[down])
    cum = np.cumsum(area[down][order])
    z_ceil = float(zc[down][order][np.searchsorted(cum, 0.1 * cum[-1])])
    up_part = tri[:, :, 2].min(1) >= z_ceil - 0.02
    if up_part.all() or not up_part.any():
        return mesh, None, None
    main = mesh.submesh([np.flatnonzero(~up_part)], append=True)
    ceil = mesh.submesh([np.flatnonzero(up_part)], append=True)
    return main, ceil, z_ceil


def _atomic_export(mesh, path: Path) -> None:
    with atomic_path(path) as tmp:
        mesh.export(tmp)


def load_mesh_geometry(path: Union[str, Path], cache_dir: Union[str, Path, None] = None, name: Optional[str] = None,
                       up_axis: str = "auto", units: Union[str, float] = "auto", split_ceiling_mesh: bool = True,
                       flight_height_m: float = 1.5, check_navigable: bool = True) -> SceneGeometry:
    """Preprocess (once, cached) a mesh file into a :class:`SceneGeometry` with ``mesh_path`` set."""

    from gleam_ms.scene_builders.catalog import default_cache_dir

    path = Path(path).expanduser()
    if not path.exists():
        raise _err(path, "file not found", "check the path (relative paths are relative to the working directory)")
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    stem = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in (name or path.stem))
    key = file_sha256(path, f"{PREPROCESS_VERSION}|{up_axis}|{units}|{split_ceiling_mesh}|{flight_height_m}")[:16]
    out_dir = cache / "meshes"
    main_p = out_dir / f"{stem}-{key}.ply"
    ceil_p = out_dir / f"{stem}-{key}-ceiling.ply"
    info_p = out_dir / f"{stem}-{key}.npz"
    if main_p.exists() and info_p.exists():
        with np.load(info_p, allow_pickle=False) as z:
            bounds = z["bounds"]
            meta = {k: z[k].item() if z[k].ndim == 0 else z[k].tolist() for k in z.files if k != "bounds"}
        return SceneGeometry(name=f"{stem}-{key[:8]}", mesh_path=str(main_p),
                             ceiling_mesh_path=str(ceil_p) if ceil_p.exists() else None,
                             bounds=bounds.astype(np.float32), metadata={"source": "mesh", "file": str(path), **meta})
    raw = _load_trimesh(path)
    mesh, info = preprocess_mesh(raw, up_axis=up_axis, units=units, source=str(path))
    lo, hi = mesh.bounds
    if check_navigable and hi[2] < flight_height_m + 0.2:
        raise _err(path, f"the scene is only {hi[2]:.2f} m high (up axis {info['up_axis']}, units {info['units']}): "
                         f"nothing to fly through at {flight_height_m} m", "pass up_axis= / units= explicitly")
    main, ceil, z_ceil = split_ceiling(mesh, flight_height_m) if split_ceiling_mesh else (mesh, None, None)
    _atomic_export(main, main_p)
    if ceil is not None:
        _atomic_export(ceil, ceil_p)
    elif ceil_p.exists():
        ceil_p.unlink()
    meta = {"up_axis": info["up_axis"], "units": info["units"], "scale": float(info["scale"]),
            "ceiling_z": float(z_ceil) if z_ceil is not None else float("nan"),
            "num_faces": int(len(mesh.faces))}
    bounds = np.stack([lo, hi]).astype(np.float32)
    with atomic_path(info_p) as tmp:
        np.savez(tmp, bounds=bounds, **{k: np.asarray(v) for k, v in meta.items()})
    return SceneGeometry(name=f"{stem}-{key[:8]}", mesh_path=str(main_p),
                         ceiling_mesh_path=str(ceil_p) if ceil is not None else None,
                         bounds=bounds, metadata={"source": "mesh", "file": str(path), **meta})


def load_mesh_folder(folder: Union[str, Path], gt_config=None, cache_dir=None, **options) -> list:
    """Load every scene of a folder spec (GLEAM-Bench layout or a plain folder of meshes) as
    :class:`gleam_ms.core.scene.Scene`; bad scenes are reported with a warning and skipped."""
    from gleam_ms.scene_builders.catalog import resolve_scenes

    scenes = []
    for src in resolve_scenes(str(folder), **options):
        try:
            scene = src.load(gt_config=gt_config, cache_dir=cache_dir)
            if not scene.ground_truth.navigable.any():
                raise _err(src.path, "no navigable area at flight height (no free space over a floor)",
                           "check up_axis/units, or that the mesh has a floor with room to fly above it")
            scenes.append(scene)
        except (MeshSceneError, ValueError, OSError) as e:
            warnings.warn(f"skipping scene {src.name}: {e}", stacklevel=2)
    return scenes
