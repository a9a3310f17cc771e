"""ManiSkill ``SceneBuilder`` that puts gleam-ms scenes into SAPIEN sub-scenes.

Each parallel env (GPU sub-scene) gets its own scene from the pool, the ReplicaCAD/AI2-THOR
pattern: envs are grouped by scene, and each scene is built once with ``set_scene_idxs`` for its
group. Box scenes are merged into one triangle mesh per surface kind (a few draw calls instead of
hundreds) and written under a content-hashed file name, because SAPIEN caches meshes by file name.
The scene needs no collision shapes: collisions are checked against the ground-truth maps.

Mesh files are rendered double-sided: SAPIEN culls back faces, and scans and CAD exports often have normals
that face out of the rooms (a box room exported as a solid renders empty from inside). Each mesh file gets a
cached copy holding every triangle in both windings, on its own vertices so that shading normals stay sound.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

import numpy as np
import trimesh

from mani_skill.utils.scene_builder import SceneBuilder

from gleam_ms.core.atomic import atomic_path
from gleam_ms.core.ply import PLY_WRITER_VERSION, export_binary_ply
from gleam_ms.core.scene import Scene, SceneGeometry
from gleam_ms.scene_builders.catalog import default_cache_dir

SURFACE_COLORS = {
    "floor": (0.62, 0.55, 0.47),
    "wall": (0.88, 0.87, 0.84),
    "furniture": (0.55, 0.38, 0.26),
    "ceiling": (0.93, 0.93, 0.93),
    "mesh": (0.8, 0.8, 0.8),
}


def boxes_to_trimesh(boxes: np.ndarray) -> trimesh.Trimesh:
    """Axis-aligned boxes (K, 6: centre, half size) -> one mesh with outward-facing triangles."""
    unit = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    boxes = np.asarray(boxes, np.float64).reshape(-1, 6)
    verts = boxes[:, None, :3] + unit.vertices[None] * boxes[:, None, 3:]
    faces = unit.faces[None] + 8 * np.arange(len(boxes))[:, None, None]
    return trimesh.Trimesh(verts.reshape(-1, 3), faces.reshape(-1, 3), process=False)


def double_sided(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` plus a reversed copy of every triangle on duplicated vertices (colours kept)."""
    vertices = np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    out = trimesh.Trimesh(np.concatenate([vertices, vertices]),
                          np.concatenate([faces, faces[:, ::-1] + len(vertices)]), process=False)
    if mesh.visual.kind == "vertex":
        out.visual.vertex_colors = np.concatenate([mesh.visual.vertex_colors] * 2)
    elif mesh.visual.kind == "face":
        out.visual.face_colors = np.concatenate([mesh.visual.face_colors] * 2)
    return out


def double_sided_file(path: str, mesh_dir: Path) -> str:
    """A cached double-sided copy of the mesh file ``path``, named by the file's path, size and modification
    time (SAPIEN caches meshes by name; a stat instead of reading the file keeps rebuilds cheap)."""
    stat = Path(path).stat()
    digest = hashlib.sha1(f"{Path(path).resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode()).hexdigest()[:16]
    out = mesh_dir / f"{Path(path).stem}-2sided-{digest}-{PLY_WRITER_VERSION}.ply"
    if not out.exists():
        with atomic_path(out) as tmp:
            export_binary_ply(double_sided(trimesh.load(path, force="mesh", process=False)), tmp)
    return str(out)


def visual_mesh_files(geometry: SceneGeometry, cache_dir: Path | None = None) -> list[tuple[str, str]]:
    """(kind, file) pairs to load for a scene, writing merged box meshes and double-sided meshes on first use."""
    files: list[tuple[str, str]] = []
    mesh_dir = (cache_dir or default_cache_dir()) / "meshes"
    if geometry.mesh_path is not None:
        files.append(("mesh", double_sided_file(str(geometry.mesh_path), mesh_dir)))
    if geometry.ceiling_mesh_path is not None:
        files.append(("ceiling", double_sided_file(str(geometry.ceiling_mesh_path), mesh_dir)))
    if len(geometry.boxes):
        kinds = np.asarray(geometry.box_kinds) if len(geometry.box_kinds) else np.full(len(geometry.boxes), "wall")
        for kind in sorted(set(kinds.tolist())):
            boxes = np.ascontiguousarray(geometry.boxes[kinds == kind], dtype=np.float32)
            digest = hashlib.sha1(boxes.tobytes()).hexdigest()[:16]
            path = mesh_dir / f"{geometry.name}-{kind}-{digest}.obj"
            if not path.exists():
                with atomic_path(path) as tmp:
                    boxes_to_trimesh(boxes).export(tmp)
            files.append((kind, str(path)))
    if not files:
        raise ValueError(f"scene {geometry.name!r} has neither boxes nor a mesh file: nothing to build")
    return files


class GleamSceneBuilder(SceneBuilder):
    """Builds one scene of ``scenes`` (a list of loaded :class:`gleam_ms.core.scene.Scene`) per sub-scene."""

    builds_lighting = False

    def __init__(self, env, scenes: Sequence[Scene], cache_dir: Path | None = None):
        super().__init__(env)
        self.scenes = list(scenes)
        self.build_configs = [s.name for s in self.scenes]
        self.cache_dir = cache_dir
        self.scene_objects: list = []

    def build(self, build_config_idxs: Sequence[int]) -> None:
        """Build scene ``build_config_idxs[e]`` into sub-scene ``e`` for every env ``e``."""
        import sapien  # local: keeps this module importable for docs without a renderer

        build_config_idxs = [int(i) for i in build_config_idxs]
        if len(build_config_idxs) != self.env.num_envs:
            raise ValueError(f"need one scene index per env ({self.env.num_envs}), got {len(build_config_idxs)}")
        self.scene_objects = []
        for config_idx in sorted(set(build_config_idxs)):
            env_idx = [e for e, c in enumerate(build_config_idxs) if c == config_idx]
            geometry = self.scenes[config_idx].geometry
            builder = self.scene.create_actor_builder()
            for kind, path in visual_mesh_files(geometry, self.cache_dir):
                material = sapien.render.RenderMaterial(base_color=(*SURFACE_COLORS.get(kind, (0.8, 0.8, 0.8)), 1.0))
                builder.add_visual_from_file(path, material=material, name=kind)
            builder.set_scene_idxs(env_idx)
            builder.initial_pose = sapien.Pose()
            self.scene_objects.append(builder.build_static(name=f"scene-{config_idx}-{geometry.name}"))

    def initialize(self, env_idx, init_config_idxs=None) -> None:
        """Scenes are static: nothing to place per episode."""


def pick_scene_idxs(requested, num_envs: int, pool_size: int, rng) -> list[int]:
    """Which scene of the pool each env builds: ``requested`` (``reset(options={"build_config_idxs": ...})``, one
    index for all envs or one per env) or a draw per env from ManiSkill's batched episode ``rng``."""
    if requested is None:
        return [int(i) for i in rng.randint(0, pool_size)]
    idxs = [int(i) for i in np.atleast_1d(requested)]
    if len(idxs) == 1 and num_envs > 1:
        idxs = idxs * num_envs
    if len(idxs) != num_envs or any(not 0 <= i < pool_size for i in idxs):
        raise ValueError(f"build_config_idxs must give {num_envs} indices in [0, {pool_size}), got {requested!r}")
    return idxs
