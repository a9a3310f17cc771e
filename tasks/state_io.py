"""The task's part of ``get_state_dict`` / ``set_state_dict``: every env's whole episode, as batched tensors.

ManiSkill's state dict holds the poses of the scene's actors; ``GLEAM-Explore-v0`` keeps most of its episode
outside the simulator. :class:`TaskStateParts` names those parts, and :func:`capture` / :func:`restore` turn
them into the ``state["task"]`` entry and back:

- ``episode/<field>``: every field of :class:`~gleam_ms.explorer.state.EpisodeState` (pose, pose
  history, covered cells, coverage, counters, the latest plan, the pending-keyframe flags);
- ``map/log_odds``, ``map/origin_xy``: the global occupancy grid (:class:`~gleam_ms.ops.mapping.OccupancyGrid`);
- ``surface/hit_bits``: the 3D coverage's observed voxels, eight to a byte (the grid is ~2 MB of bools per
  env, and RecordEpisode stores a state per step); its targets come with the scene;
- ``pose_noise/offset_xy``, ``pose_noise/offset_yaw``: the current pose error;
- ``truth_map``, ``reconstruction`` (only under the "observation" noise model with noise on): the map of the
  true images that coverage scores, and the 3D voxels of the noisy ones;
- ``elapsed_steps``: ManiSkill's step counter (the time limit and the end-of-episode bonus read it);
- ``scene_idxs``: which scene each env holds, and ``scene_digests``: a content digest of each (its ground truth); a
  state restores only into the same scenes, not merely ones at the same index. Every entry is checked before
  anything is written (:func:`prepare`), so a state that does not fit leaves the env as it was.

Every entry has one row per env, so RecordEpisode can stack states over time and ``env_idx`` restores some
rows. ``episode/last_path`` is padded to a fixed width for that (:func:`path_capacity`). What the task derives
from these (map codes, egocentric map, the keyframe's images and rays) is recomputed on restore.

Not in the state: torch's global random generator, from which depth and pose noise draw; with noise on,
restore it too (``torch.get_rng_state`` / ``torch.set_rng_state``) for identical draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional

import torch

from gleam_ms.explorer.core import Explorer
from gleam_ms.explorer.state import EpisodeState
from gleam_ms.ops.depth import PoseNoise
from gleam_ms.ops.mapping import OccupancyGrid
from gleam_ms.ops.metrics import SurfaceCoverage3D

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

__all__ = ["TASK_KEY", "TaskStateParts", "capture", "parts_of", "restore_task_state_dict", "task_state_dict", "path_capacity", "prepare", "restore", "scene_digest"]

TASK_KEY = "task"
"""The key of the task's entry in ``env.get_state_dict()``."""


@dataclass
class TaskStateParts:
    """The objects that hold a running episode outside the simulator (all with one row per env)."""

    episode: EpisodeState
    """Pose, coverage, counters and the latest plan."""
    grid: OccupancyGrid
    """The global log-odds map."""
    surface: SurfaceCoverage3D
    """The 3D coverage's observed voxels."""
    pose_noise: PoseNoise
    """The current pose error."""
    elapsed_steps: torch.Tensor
    """(B,) ManiSkill's step counter (written in place on restore)."""
    scene_idxs: list[int]
    """The scene of each env."""
    path_capacity: int
    """Width ``episode/last_path`` is padded to."""
    scene_digests: Optional[torch.Tensor] = None
    """(B, 16) uint8 content digest of each env's scene (its ground truth): a state restores only into the scene it
    was saved in, not merely one at the same index. None: not checked."""
    truth_grid: Optional[OccupancyGrid] = None
    """The map of the true images that coverage scores, where it is kept apart from ``grid`` (noise model
    "observation"); None otherwise."""
    reconstruction: Optional[SurfaceCoverage3D] = None
    """The 3D voxels of the noisy images, where kept apart from ``surface``; None otherwise."""


def scene_digest(ground_truth: Any) -> torch.Tensor:
    """(16,) uint8 content digest of a scene's ground truth (its maps and 3D target): what a state belongs to."""
    h = ground_truth.content_hash(("origin_xy", "occupancy", "navigable", "voxel_origin", "observable_voxels"))
    return torch.frombuffer(bytearray(h.digest()[:16]), dtype=torch.uint8).clone()


def path_capacity(max_path_length_m: float, cell_size_m: float) -> int:
    """Cells of the longest path the planner accepts (each step costs at least one cell), plus its start."""
    return int(math.ceil(max_path_length_m / cell_size_m)) + 2


def parts_of(explorer: Explorer, elapsed_steps: torch.Tensor, scene_idxs: list[int],
             scene_digests: Optional[torch.Tensor]) -> TaskStateParts:
    """The state parts of a task's explorer core, its step counters and its scenes."""
    cfg = explorer.cfg
    return TaskStateParts(
        episode=explorer.state, grid=explorer.mapper.grid, surface=explorer.coverage.surface,
        pose_noise=explorer.belief.noise, truth_grid=explorer.mapper.truth_grid,
        reconstruction=explorer.coverage.reconstruction, elapsed_steps=elapsed_steps, scene_idxs=scene_idxs,
        scene_digests=scene_digests, path_capacity=path_capacity(cfg.max_path_length_m, cfg.map_cell_size_m))


def capture(parts: TaskStateParts) -> dict[str, Any]:
    """The ``state["task"]`` entry: copies of every part, nested dicts of (B, ...) tensors."""
    episode = {name: getattr(parts.episode, name).clone() for name in EpisodeState.field_names()}
    episode["last_path"] = _pad_paths(parts.episode.last_path, parts.episode.last_path_lengths, parts.path_capacity)
    device = parts.elapsed_steps.device
    state = dict(
        episode=episode,
        map=_capture_grid(parts.grid),
        surface=dict(hit_bits=_pack_bits(parts.surface.hit)),
        pose_noise=dict(offset_xy=parts.pose_noise.offset_xy.clone(), offset_yaw=parts.pose_noise.offset_yaw.clone()),
        elapsed_steps=parts.elapsed_steps.clone(),
        scene_idxs=torch.tensor(parts.scene_idxs, dtype=torch.long, device=device),
    )
    if parts.scene_digests is not None:
        state["scene_digests"] = parts.scene_digests.clone()
    if parts.truth_grid is not None:
        state["truth_map"] = _capture_grid(parts.truth_grid)
    if parts.reconstruction is not None:
        state["reconstruction"] = dict(hit_bits=_pack_bits(parts.reconstruction.hit))
    return state


def _capture_grid(grid: OccupancyGrid) -> dict[str, torch.Tensor]:
    return dict(log_odds=grid.log_odds.clone(), origin_xy=grid.origin_xy.clone())


def _grid_writes(grid: OccupancyGrid, saved: Mapping[str, Any], rows: torch.Tensor, name: str) -> list:
    log_odds = _rows(saved["log_odds"], grid.log_odds, len(rows), f"{name}/log_odds")
    origin = _rows(saved["origin_xy"], grid.origin_xy, len(rows), f"{name}/origin_xy")

    def write() -> None:
        grid.log_odds[rows] = log_odds
        grid.origin_xy[rows] = origin
    return [write]


def _hit_writes(surface: SurfaceCoverage3D, saved: Mapping[str, Any], rows: torch.Tensor, name: str) -> list:
    hit_bits = _tensor(saved["hit_bits"], torch.uint8, rows.device)
    hits = _unpack_bits(hit_bits, surface.grid_shape, f"{name}/hit_bits")
    if hits.shape[0] != len(rows):
        raise ValueError(f"state entry task/{name}/hit_bits holds {hits.shape[0]} rows, {len(rows)} envs are restored")
    return [lambda: surface.load_hits(rows, hits)]


def restore(parts: TaskStateParts, state: Mapping[str, Any], env_idx: Optional[torch.Tensor] = None) -> None:
    """Write a :func:`capture`\\ d entry (tensors or numpy arrays, e.g. read back from a trajectory file) into the
    rows ``env_idx`` of every part (all rows if None); ``state`` holds one row per restored env. Everything is
    checked before anything is written (:func:`prepare`)."""
    for write in prepare(parts, state, env_idx):
        write()


def prepare(parts: TaskStateParts, state: Mapping[str, Any], env_idx: Optional[torch.Tensor] = None) -> list:
    """Check a :func:`capture`\\ d entry against the env and return the writes that restore it (callables, in order).

    Nothing is written here: a state from another scene or configuration raises (one line) while the env is as it
    was, so the caller can check the whole state before it writes any of it (the actors' poses included).
    """
    device = parts.elapsed_steps.device
    rows = torch.arange(len(parts.scene_idxs), device=device) if env_idx is None else \
        torch.as_tensor(env_idx, dtype=torch.long, device=device).reshape(-1)
    saved_scenes = _tensor(state["scene_idxs"], torch.long, device).reshape(-1).tolist()
    held = [parts.scene_idxs[i] for i in rows.tolist()]
    if saved_scenes != held:
        raise ValueError(f"the state was saved in scenes {saved_scenes}, these envs hold scenes {held}: reset with "
                         f"options={{'reconfigure': True, 'build_config_idxs': {saved_scenes}}} first")
    if parts.scene_digests is not None and "scene_digests" in state:
        saved_digests = _tensor(state["scene_digests"], torch.uint8, device).reshape(len(rows), -1)
        differ = [int(r) for r, a, b in zip(rows.tolist(), saved_digests, parts.scene_digests[rows])
                  if not torch.equal(a, b)]
        if differ:
            raise ValueError(f"the state was saved in another scene than envs {differ} hold (same index, other "
                             "content: another scene spec or an edited mesh); restore it into the env it came from")
    writes: list = []
    episode = parts.episode
    saved = state["episode"]
    for name in EpisodeState.field_names():
        if name == "last_path":
            continue
        buf = getattr(episode, name).clone()  # new tensors: callers may hold the old ones (and caches key on them)
        buf[rows] = _rows(saved[name], buf, len(rows), f"episode/{name}")
        writes.append(lambda name=name, buf=buf: setattr(episode, name, buf))
    writes.append(_path_write(episode, _tensor(saved["last_path"], torch.long, device), rows, parts.path_capacity))
    writes += _grid_writes(parts.grid, state["map"], rows, "map")
    writes += _hit_writes(parts.surface, state["surface"], rows, "surface")
    for part, key, part_writes in ((parts.truth_grid, "truth_map", _grid_writes),
                                   (parts.reconstruction, "reconstruction", _hit_writes)):
        if (part is None) != (key not in state):
            raise ValueError(f"state entry task/{key} is {'missing' if part is not None else 'present'}, and this "
                             "env's noise settings need the opposite: restore into an env of the same config")
        if part is not None:
            writes += part_writes(part, state[key], rows, key)
    noise = parts.pose_noise
    offset_xy = _rows(state["pose_noise"]["offset_xy"], noise.offset_xy, len(rows), "pose_noise/offset_xy")
    offset_yaw = _rows(state["pose_noise"]["offset_yaw"], noise.offset_yaw, len(rows), "pose_noise/offset_yaw")
    elapsed = _rows(state["elapsed_steps"], parts.elapsed_steps, len(rows), "elapsed_steps")

    def write_noise_and_steps() -> None:
        noise.offset_xy = noise.offset_xy.clone()  # _draw rebinds these; never write into a tensor a caller holds
        noise.offset_yaw = noise.offset_yaw.clone()
        noise.offset_xy[rows] = offset_xy
        noise.offset_yaw[rows] = offset_yaw
        parts.elapsed_steps[rows] = elapsed
    writes.append(write_noise_and_steps)
    return writes


def _tensor(value: Any, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(value, device=device).to(dtype)


def _rows(value: Any, like: torch.Tensor, n: int, name: str) -> torch.Tensor:
    """``value`` as ``n`` rows of ``like``'s dtype, device and row shape; a one-line error otherwise."""
    rows = _tensor(value, like.dtype, like.device)
    if tuple(rows.shape) != (n, *like.shape[1:]):
        raise ValueError(f"state entry task/{name} has shape {tuple(rows.shape)}, this env needs "
                         f"{(n, *like.shape[1:])} (a state of another scene or configuration?)")
    return rows


_BIT_WEIGHTS = torch.tensor([1, 2, 4, 8, 16, 32, 64, 128], dtype=torch.uint8)


def _pack_bits(mask: torch.Tensor) -> torch.Tensor:
    """(B, ...) bool -> (B, ceil(N / 8)) uint8, N = the cells per row, eight cells to a byte (low bit first)."""
    flat = mask.reshape(mask.shape[0], -1)
    pad = (-flat.shape[1]) % 8
    flat = torch.nn.functional.pad(flat.to(torch.uint8), (0, pad)).reshape(flat.shape[0], -1, 8)
    return (flat * _BIT_WEIGHTS.to(flat.device)).sum(-1, dtype=torch.uint8)


def _unpack_bits(bits: torch.Tensor, shape: tuple[int, ...], name: str = "surface/hit_bits") -> torch.Tensor:
    """Inverse of :func:`_pack_bits`: (n, ceil(N / 8)) uint8 -> (n, *shape) bool."""
    cells = math.prod(shape)
    if bits.dim() != 2 or bits.shape[1] != (cells + 7) // 8:
        raise ValueError(f"state entry task/{name} has shape {tuple(bits.shape)}, this env needs "
                         f"(n, {(cells + 7) // 8})")
    unpacked = (bits[..., None] & _BIT_WEIGHTS.to(bits.device)) != 0
    return unpacked.reshape(bits.shape[0], -1)[:, :cells].reshape(bits.shape[0], *shape)


def _pad_paths(paths: torch.Tensor, lengths: torch.Tensor, capacity: int) -> torch.Tensor:
    """(B, L, 2) paths as (B, capacity, 2), padded with -1 (cells past each path's length are never read)."""
    if lengths.numel() and int(lengths.max()) > capacity:
        raise ValueError(f"a planned path of {int(lengths.max())} cells exceeds the state's capacity {capacity}")
    out = torch.full((paths.shape[0], capacity, 2), -1, dtype=torch.long, device=paths.device)
    width = min(paths.shape[1], capacity)
    out[:, :width] = paths[:, :width]
    return out


def _path_write(episode: EpisodeState, saved: torch.Tensor, rows: torch.Tensor, capacity: int):
    """The write of saved (n, capacity, 2) paths into ``rows`` of ``last_path``, as wide as the longest path."""
    if saved.shape[1:] != (capacity, 2) or saved.shape[0] != len(rows):
        raise ValueError(f"state entry task/episode/last_path has shape {tuple(saved.shape)}, this env needs "
                         f"({len(rows)}, {capacity}, 2)")

    def write() -> None:
        paths = _pad_paths(episode.last_path, episode.last_path_lengths, capacity)
        paths[rows] = saved
        width = int(episode.last_path_lengths.max()) if episode.last_path_lengths.numel() else 0
        episode.last_path = paths[:, :width].contiguous()
    return write


def task_state_dict(env: "GleamExploreEnv") -> dict:
    """``env.get_state_dict()``: the actors' poses and, under :data:`TASK_KEY`, every env's whole episode."""
    state = env.scene.get_sim_state()
    state.setdefault("actors", {})
    state.setdefault("articulations", {})  # BaseEnv.set_state indexes both keys
    if env.episode is not None:  # None only inside BaseEnv.__init__, before the first scenes
        state[TASK_KEY] = capture(_parts_of_task(env))
    return state


def restore_task_state_dict(env: "GleamExploreEnv", state: dict, env_idx: Optional[torch.Tensor],
                            set_actor_state: Callable) -> None:
    """``env.set_state_dict(state, env_idx)``: stepping on is then as if never having left. ``set_actor_state`` is
    ManiSkill's own ``BaseEnv.set_state_dict`` (the actors' poses); a state without :data:`TASK_KEY` (an older
    trajectory) restores those only."""
    if TASK_KEY not in state:
        set_actor_state(env, state, env_idx)
        return
    # Check the whole task entry before writing anything, the actors' poses included.
    writes = prepare(_parts_of_task(env), state[TASK_KEY], env_idx)
    set_actor_state(env, state, env_idx)
    for write in writes:
        write()
    # What derives from the episode: the map codes, the egocentric map, the keyframe's images and rays.
    env.explorer.forget_derived()
    depth_m, intrinsic, cam2world = env._render_rays()  # the restored poses' images (no depth noise)
    if env.cfg.pose_noise_std_m > 0:
        cam2world = env.pose_noise.apply_to_cam2world(cam2world, env.agent_xy)
    env.explorer.keyframe_rays = (depth_m, intrinsic, cam2world)


def _parts_of_task(env: "GleamExploreEnv") -> TaskStateParts:
    return parts_of(env.explorer, env._elapsed_steps, env.scene_idxs, env._scene_digests)
