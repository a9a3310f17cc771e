"""Scene catalog: cheap, picklable scene handles and the scene-spec grammar.

Spec grammar (``resolve_scenes(spec)``; a list/tuple of specs, or one string with comma-separated specs, is the
concatenation in order):

``"default"``
    One built-in procedural 4-room apartment, seed 0 (``procthor-4-room-0``).
``"procthor-<program>:<split>"``
    The GLEAM-Bench ProcTHOR category ``program`` (``4-room``, ``5-room``, ``2-bed-2-bath``, ``7-room-3-bed``,
    ``8-room-3-bed``, ``12-room``, ``12-room-3-bed``), ``split`` in ``train``/``test``, with the paper's counts
    (appendix table: train 256/164/256/96/28/64/32, test 28/0/24/18/0/0/6). Train seeds are ``0 .. n-1``, test seeds
    ``1_000_000 + (0 .. n-1)``: disjoint. A category with 0 scenes in the split raises ``ValueError``
    (ask for a count, below).
``"procthor:<split>"``
    All seven categories (896 train, 76 test scenes), in the table's order.
``"...:<split>:<N>"``
    The first ``N`` scenes of that split's seed sequence (``N`` may exceed the paper's count; the sequence simply
    continues, still disjoint from the other split). For ``procthor:<split>:<N>`` it is ``N`` per category.
``"procthor-<program>-<seed>"``
    One house (the scene's own name).
``"diverse-<family>:<split>[:<N>]"``, ``"diverse:<split>[:<N>]"``, ``"diverse-<family>-<seed>"``
    The diverse procedural families (:mod:`gleam_ms.scene_builders.diverse`: ``open-plan``, ``offices``,
    ``institutional``, ``open-air``) with counts train 48/40/16/24, test 20/16/6/10, the same seed ranges as
    ProcTHOR; ``diverse:<split>`` is all four (``N`` per family).
``"gleambench-like:<split>[:<N>]"``
    ``procthor:<split>`` then ``diverse:<split>``: 1,024 train and 128 test scenes, GLEAM-Bench's counts
    (``N`` per category and family).
``"awkward:test[:<N>]"``
    The awkward-layout test set: the first ``N`` (default 3) test houses of each diverse family, then the
    project's awkward meshes (:mod:`gleam_ms.scene_builders.awkward_meshes`: ``round-hall``, ``courtyard-ring``,
    ``l-loft``), 15 scenes; ``N`` counts the diverse houses only (``awkward:test:0`` is the meshes alone).
``"awkward-<shape>"``
    One awkward mesh, e.g. ``awkward-l-loft``.
a mesh file path (``.obj .ply .glb .gltf .stl .dae .off``)
    One preprocessed mesh scene (see :mod:`gleam_ms.scene_builders.mesh_dataset`).
a ``.json`` path
    One ProcTHOR house JSON (see :mod:`gleam_ms.scene_builders.procthor_json`).
a folder
    GLEAM-Bench layout (``<folder>/obj/*.obj``, or several ``<folder>/<split>/obj``; without ``obj/``, the meshes
    that ``urdf/*.urdf`` reference; ``gt/`` is ignored, we recompute the ground truth), or any folder of mesh files
    and house JSONs (non-recursive), sorted naturally (``scene_2`` before ``scene_10``). The group of each scene is
    its split folder's name (e.g. ``eval_128``).

Loading (``SceneSource.load``) builds the geometry and computes the ground truth, cached on disk in
``$GLEAM_MS_CACHE`` or ``~/.cache/gleam_ms`` under ``gt/<name>-<hash>.npz``; the hash covers the geometry content,
the ground-truth config and :data:`~gleam_ms.scene_builders.ground_truth.GT_VERSION`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from gleam_ms.core.atomic import atomic_path
from gleam_ms.core.file_digest import file_sha256
from gleam_ms.core.scene import Scene, SceneGeometry, SceneGroundTruth
from gleam_ms.scene_builders.awkward_meshes import AWKWARD_SHAPES, awkward_mesh_file
from gleam_ms.scene_builders.ground_truth import (GroundTruthConfig, check_ground_truth_fits, compute_ground_truth,
                                                config_hash)
from gleam_ms.scene_builders.diverse import DIVERSE_COUNTS, FAMILIES, diverse_name, generate_diverse
from gleam_ms.scene_builders.procedural import PROGRAMS, generate_apartment, scene_name

__all__ = [
    "AWKWARD_PER_FAMILY",
    "BENCH_COUNTS",
    "MESH_EXTENSIONS",
    "SceneSource",
    "TEST_SEED_OFFSET",
    "default_cache_dir",
    "geometry_hash",
    "resolve_scenes",
    "split_seeds",
]

BENCH_COUNTS: dict[str, tuple[int, int]] = {
    "4-room": (256, 28),
    "5-room": (164, 0),
    "2-bed-2-bath": (256, 24),
    "7-room-3-bed": (96, 18),
    "8-room-3-bed": (28, 0),
    "12-room": (64, 0),
    "12-room-3-bed": (32, 6),
}
"""GLEAM-Bench ProcTHOR categories: (train, test) scene counts (paper appendix, data-source table)."""

TEST_SEED_OFFSET = 1_000_000
AWKWARD_PER_FAMILY = 3
"""Test houses per diverse family in ``awkward:test``."""
MESH_EXTENSIONS = (".obj", ".ply", ".glb", ".gltf", ".stl", ".dae", ".off")

log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    env = os.environ.get("GLEAM_MS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "gleam_ms"


def split_seeds(program: str, split: str, count: Optional[int] = None,
                counts: Optional[dict] = None) -> list[int]:
    """Seeds of a split: train ``0 .. n-1``, test ``TEST_SEED_OFFSET + (0 .. n-1)``; ``counts`` defaults to
    :data:`BENCH_COUNTS` (pass ``DIVERSE_COUNTS`` for the diverse families)."""
    counts = BENCH_COUNTS if counts is None else counts
    if program not in counts:
        label = "ProcTHOR category" if counts is BENCH_COUNTS else "category"
        raise ValueError(f"unknown {label} {program!r}; valid: {list(counts)}")
    if split not in ("train", "test"):
        raise ValueError(f"unknown split {split!r}; valid: 'train', 'test'")
    n = counts[program][0 if split == "train" else 1] if count is None else int(count)
    base = 0 if split == "train" else TEST_SEED_OFFSET
    return [base + k for k in range(n)]


# ---------------------------------------------------------------------------------------------------------------
# hashing and the on-disk cache
# ---------------------------------------------------------------------------------------------------------------


def geometry_hash(geometry: SceneGeometry) -> str:
    """Content hash of everything the ground truth depends on."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(np.asarray(geometry.boxes, np.float32)).tobytes())
    h.update("|".join(geometry.box_kinds).encode())
    h.update(np.ascontiguousarray(np.asarray(geometry.bounds, np.float32)).tobytes())
    h.update(json.dumps(geometry.metadata.get("footprint_rects"), default=float).encode())
    for p in (geometry.mesh_path, geometry.ceiling_mesh_path):
        h.update(b"|mesh:" + (file_sha256(p).encode() if p else b"-"))
    return h.hexdigest()


_GT_ARRAYS = ("origin_xy", "occupancy", "layout", "layout_reference", "navigable", "start_area", "fence", "surface_points",
              "voxel_origin", "voxel_size_m", "surface_voxels", "observable_voxels", "bounds")


def _save_gt(gt: SceneGroundTruth, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(getattr(gt, k)) for k in _GT_ARRAYS}
    arrays["scalars"] = np.array([gt.cell_size_m, gt.flight_height_m], np.float64)
    arrays["voxel_shape"] = np.asarray(gt.voxel_shape, np.int64)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def _load_gt(path: Path) -> SceneGroundTruth:
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    return SceneGroundTruth(
        cell_size_m=float(d["scalars"][0]),
        flight_height_m=float(d["scalars"][1]),
        voxel_shape=tuple(int(v) for v in d["voxel_shape"]),
        **{k: d[k] for k in _GT_ARRAYS},
    )


# ---------------------------------------------------------------------------------------------------------------
# scene handles
# ---------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneSource:
    """A cheap, picklable handle of one scene. ``load()`` builds it (geometry + cached ground truth)."""

    name: str
    group: str
    """For per-group metrics: the procedural program (``procthor-4-room``) or the dataset/folder name."""
    kind: str
    """"procedural", "diverse", "mesh", "awkward_mesh" (``program`` names the shape) or "procthor_json"."""
    program: Optional[str] = None
    seed: Optional[int] = None
    path: Optional[str] = None
    options: tuple = ()
    """Sorted (key, value) pairs passed to the mesh / JSON importer (e.g. ("up_axis", "y"), ("units", "cm"))."""

    def geometry(self, cache_dir: Union[str, Path, None] = None) -> SceneGeometry:
        cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        opts = dict(self.options)
        if self.kind == "procedural":
            return generate_apartment(self.program, int(self.seed))
        if self.kind == "diverse":
            return generate_diverse(self.program, int(self.seed), cache_dir=cache)
        if self.kind == "mesh":
            from gleam_ms.scene_builders.mesh_dataset import load_mesh_geometry

            return load_mesh_geometry(self.path, cache_dir=cache, name=self.name, **opts)
        if self.kind == "awkward_mesh":  # the file is written into the cache on first use
            from gleam_ms.scene_builders.mesh_dataset import load_mesh_geometry

            return load_mesh_geometry(awkward_mesh_file(self.program, cache), cache_dir=cache, name=self.name)
        if self.kind == "procthor_json":
            from gleam_ms.scene_builders.procthor_json import load_procthor_json

            return load_procthor_json(self.path, name=self.name, **opts)
        raise ValueError(f"unknown scene kind {self.kind!r}")

    def gt_cache_path(self, geometry: SceneGeometry, gt_config: GroundTruthConfig, cache_dir=None) -> Path:
        cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        key = hashlib.sha256((geometry_hash(geometry) + config_hash(gt_config)).encode()).hexdigest()[:20]
        return cache / "gt" / f"{geometry.name}-{key}.npz"

    def load(self, gt_config: Optional[GroundTruthConfig] = None, cache_dir: Union[str, Path, None] = None) -> Scene:
        cfg = gt_config or GroundTruthConfig()
        geom = self.geometry(cache_dir)
        path = self.gt_cache_path(geom, cfg, cache_dir)
        gt = None
        if path.exists():
            try:
                gt = _load_gt(path)
            except Exception:  # corrupt / truncated file: recompute
                gt = None
        if gt is None:
            check_ground_truth_fits(geom, cfg)
            gt = compute_ground_truth(geom, cfg)
            if not gt.navigable.any():
                raise ValueError(
                    f"{self.path or self.name}: no navigable area at flight height {cfg.flight_height_m} m (no free "
                    f"space over a floor, {cfg.drone_radius_m} m from obstacles; scene bounds "
                    f"{np.round(geom.bounds, 2).tolist()}). Fix: check up_axis= / units=, and that the mesh has a "
                    f"floor below {cfg.flight_height_m - cfg.height_band_m:.2f} m with room to fly above it")
            try:
                _save_gt(gt, path)
            except OSError:
                pass  # read-only cache: still usable, just not cached
        if not np.asarray(gt.layout).any():
            log.warning("%s has no layout cells (no wall or obstacle within the drone's band at %.2f m): its 2D coverage "
                        "is always 0 and only 3D coverage measures it; check the scene's units and up axis, or its "
                        "flight height", self.path or self.name, cfg.flight_height_m)
        return Scene(geometry=geom, ground_truth=gt)


# ---------------------------------------------------------------------------------------------------------------
# spec resolution
# ---------------------------------------------------------------------------------------------------------------

_VALID_FORMS = (
    "valid scene specs: 'default'; 'procthor:train' / 'procthor:test' (all categories); "
    "'procthor-<program>:<train|test>' with program in " + ", ".join(PROGRAMS) + "; an optional count suffix "
    "':<N>' (first N scenes of the split, per category for 'procthor:<split>:<N>'); 'procthor-<program>-<seed>' "
    "(one house); 'diverse-<family>:<train|test>[:<N>]', 'diverse:<train|test>[:<N>]' or 'diverse-<family>-<seed>' "
    "with family in " + ", ".join(FAMILIES) + "; 'gleambench-like:<train|test>[:<N>]' (procthor plus diverse); "
    "'awkward:test[:<N>]' (the awkward-layout test set) or 'awkward-<shape>' with shape in " +
    ", ".join(AWKWARD_SHAPES) + "; a mesh file (" + " ".join(MESH_EXTENSIONS) + "); a ProcTHOR house .json; "
    "a folder of meshes or "
    "in GLEAM-Bench layout (<split>/obj/*.obj); or a list of these"
)

_SPLIT_RE = re.compile(r"^procthor(?:-(?P<prog>[a-z0-9-]+?))?:(?P<split>[a-z]+)(?::(?P<n>\d+))?$")
_SINGLE_RE = re.compile(r"^procthor-(?P<prog>[a-z0-9-]+)-(?P<seed>\d+)$")
_DIVERSE_SPLIT_RE = re.compile(r"^(?P<set>diverse|gleambench-like|awkward)(?:-(?P<fam>[a-z-]+?))?:(?P<split>[a-z]+)"
                               r"(?::(?P<n>\d+))?$")
_DIVERSE_SINGLE_RE = re.compile(r"^diverse-(?P<fam>[a-z-]+?)-(?P<seed>\d+)$")
_AWKWARD_SINGLE_RE = re.compile(r"^awkward-(?P<shape>[a-z-]+)$")


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def _procedural(program: str, seed: int) -> SceneSource:
    return SceneSource(name=scene_name(program, seed), group=f"procthor-{program}", kind="procedural",
                       program=program, seed=int(seed))


def _diverse(family: str, seed: int) -> SceneSource:
    return SceneSource(name=diverse_name(family, seed), group=f"diverse-{family}", kind="diverse", program=family,
                       seed=int(seed))


def _awkward_mesh(shape: str) -> SceneSource:
    return SceneSource(name=f"awkward-{shape}", group="awkward-mesh", kind="awkward_mesh", program=shape)


def _diverse_set(s: str, match: re.Match) -> list[SceneSource]:
    """``diverse[-<family>]:<split>[:N]``, ``gleambench-like:<split>[:N]`` and ``awkward:test[:N]``."""
    which, fam, split, n = match.group("set"), match.group("fam"), match.group("split"), match.group("n")
    count = None if n is None else int(n)
    if split not in ("train", "test"):
        raise ValueError(f"unknown split {split!r} in {s!r}; " + _VALID_FORMS)
    if fam is not None and which != "diverse":
        raise ValueError(f"{s!r}: '{which}' takes no family; for one family use 'diverse-<family>:{split}'")
    if fam is not None and fam not in FAMILIES:
        raise ValueError(f"unknown diverse family {fam!r} in {s!r}; " + _VALID_FORMS)
    if which == "awkward":
        if split != "test":
            raise ValueError(f"{s!r}: the awkward-layout set is a test set; use 'awkward:test' (train on "
                             f"'diverse:train' instead)")
        count = AWKWARD_PER_FAMILY if count is None else count
    out = []
    if which == "gleambench-like":
        out = [_procedural(p, sd) for p in BENCH_COUNTS for sd in split_seeds(p, split, count)]
    for f in [fam] if fam else FAMILIES:
        out += [_diverse(f, sd) for sd in split_seeds(f, split, count, DIVERSE_COUNTS)]
    if which == "awkward":
        out += [_awkward_mesh(shape) for shape in AWKWARD_SHAPES]
    if not out:
        base = s if count is None else s.rsplit(":", 1)[0]
        raise ValueError(f"{s!r} is empty; ask for a count of at least 1, e.g. '{base}:10'")
    return out


def _mesh_files(folder: Path) -> list[Path]:
    return sorted([p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS + (".json",)],
                  key=_natural_key)


def _is_split_dir(d: Path) -> bool:
    return (d / "obj").is_dir() or (d / "urdf").is_dir()


def _split_files(d: Path) -> list[Path]:
    """GLEAM-Bench split folder: meshes in obj/; without obj/, the meshes the urdf/*.urdf files reference.
    (gt/ holds the reference implementation's torch ground truth; we recompute ours with our definitions.)"""
    if (d / "obj").is_dir():
        return _mesh_files(d / "obj")
    out = []
    for u in sorted((d / "urdf").glob("*.urdf"), key=_natural_key):
        for ref in re.findall(r'filename\s*=\s*"([^"]+)"', u.read_text(errors="replace")):
            p = (u.parent / ref).resolve()
            if p.suffix.lower() in MESH_EXTENSIONS and p not in out:
                out.append(p)
    return out


def _folder_sources(folder: Path, options: tuple) -> list[SceneSource]:
    groups: list[tuple[str, list[Path]]] = []
    if _is_split_dir(folder):
        groups.append((folder.name, _split_files(folder)))
    else:
        subs = sorted([d for d in folder.iterdir() if d.is_dir() and _is_split_dir(d)], key=_natural_key)
        if subs:
            groups.extend((d.name, _split_files(d)) for d in subs)
        else:
            groups.append((folder.name, _mesh_files(folder)))
    out = []
    for group, files in groups:
        for f in files:
            out.append(_file_source(f, options, group=group))
    if not out:
        raise ValueError(f"scene folder {str(folder)!r} holds no mesh files ({' '.join(MESH_EXTENSIONS)}) nor an "
                         f"obj/ subfolder; " + _VALID_FORMS)
    return out


def _file_source(path: Path, options: tuple, group: Optional[str] = None) -> SceneSource:
    path = path.resolve()
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem)
    grp = group or re.sub(r"[^A-Za-z0-9_.-]+", "_", path.parent.name if path.parent.name != "obj" else
                          path.parent.parent.name)
    if path.suffix.lower() == ".json":
        return SceneSource(name=f"{grp}-{stem}", group=grp, kind="procthor_json", path=str(path), options=options)
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise ValueError(f"{str(path)!r}: unsupported file type {path.suffix!r}; " + _VALID_FORMS)
    return SceneSource(name=f"{grp}-{stem}", group=grp, kind="mesh", path=str(path), options=options)


def resolve_scenes(spec: Union[str, os.PathLike, Sequence], **options) -> list[SceneSource]:
    """Resolve a scene spec (see the module doc) to a list of :class:`SceneSource`.

    ``options`` (e.g. ``up_axis="y"``, ``units="cm"``) go to the mesh / JSON importers of file and folder specs.
    """
    opts = tuple(sorted(options.items()))
    if isinstance(spec, (list, tuple)):
        out: list[SceneSource] = []
        for s in spec:
            out.extend(resolve_scenes(s, **options))
        return out
    if isinstance(spec, SceneSource):
        return [spec]
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str):
        raise ValueError(f"scene spec must be a string, path or list, got {type(spec).__name__}; " + _VALID_FORMS)
    s = spec.strip()
    if not s:
        raise ValueError("empty scene spec; " + _VALID_FORMS)
    if "," in s and not os.path.exists(s):
        return resolve_scenes([p for p in s.split(",") if p.strip()], **options)
    if s == "default":
        return [_procedural("4-room", 0)]
    m = _SPLIT_RE.match(s)
    if m:
        prog, split, n = m.group("prog"), m.group("split"), m.group("n")
        if split not in ("train", "test"):
            raise ValueError(f"unknown split {split!r} in {s!r}; " + _VALID_FORMS)
        progs = [prog] if prog else list(BENCH_COUNTS)
        for p in progs:
            if p not in BENCH_COUNTS:
                raise ValueError(f"unknown ProcTHOR category {p!r} in {s!r}; " + _VALID_FORMS)
        out = [_procedural(p, sd) for p in progs for sd in split_seeds(p, split, None if n is None else int(n))]
        if not out:
            base = f"procthor{'-' + prog if prog else ''}:{split}"
            what = f"a count of 0 selects none" if n is not None else \
                f"GLEAM-Bench has 0 {split} scenes of {prog!r}"
            raise ValueError(f"{s!r} is empty: {what}; ask for a count of at least 1, e.g. '{base}:10' (10 houses "
                             f"{'' if prog else 'per category '}from the {split} seed range)")
        return out
    m = _SINGLE_RE.match(s)
    if m and m.group("prog") in PROGRAMS:
        return [_procedural(m.group("prog"), int(m.group("seed")))]
    m = _DIVERSE_SPLIT_RE.match(s)
    if m:
        return _diverse_set(s, m)
    m = _DIVERSE_SINGLE_RE.match(s)
    if m:
        if m.group("fam") not in FAMILIES:
            raise ValueError(f"unknown diverse family {m.group('fam')!r} in {s!r}; " + _VALID_FORMS)
        return [_diverse(m.group("fam"), int(m.group("seed")))]
    m = _AWKWARD_SINGLE_RE.match(s)
    if m and m.group("shape") in AWKWARD_SHAPES:
        return [_awkward_mesh(m.group("shape"))]
    p = Path(s).expanduser()
    if p.is_dir():
        return _folder_sources(p, opts)
    if p.is_file():
        return [_file_source(p, opts)]
    if p.suffix.lower() in MESH_EXTENSIONS + (".json",) or os.sep in s:
        raise ValueError(f"scene file {s!r} does not exist (check the path; relative paths are relative to "
                         f"{os.getcwd()!r})")
    raise ValueError(f"unknown scene spec {s!r}; " + _VALID_FORMS)
