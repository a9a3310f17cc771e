"""Top-down pictures of scenes, for the docs and for checking a data set.

    python -m gleam_ms.tools.preview procthor-4-room:test:3 --out previews/
    python -m gleam_ms.tools.preview procthor-12-room-5 --out previews/ --size 768
    python -m gleam_ms.tools.preview path/to/scenes_folder --out previews/ --max-scenes 20 --sheet

For every scene of the spec it writes ``<out>/<scene name>.png``: a header (name, rooms, floor area, ceiling
height), the orthographic bird's-eye render with the ceiling cut away (the task's render camera, see
:mod:`gleam_ms.tasks.rendering`), and beside it the scene's ground truth in the same view, pixel-aligned:
navigable space (light), the start area (green tint), obstacles at flight height (dark), the coverage
target layout (red) and the clearance band the drone's radius takes off (grey). ``--sheet`` adds
``<out>/sheet.png``, a contact sheet of all bird's-eye renders with their names.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
from pathlib import Path
from typing import Optional, Sequence

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")

import numpy as np
import torch

from gleam_ms.cli_common import configure_logging
from gleam_ms.presentation import drawing as vis

log = logging.getLogger(__name__)

__all__ = ["GT_PALETTE", "ground_truth_panel", "scene_picture", "preview", "main"]

GT_PALETTE = torch.tensor(
    [
        (58, 60, 66),     # 0 outside the building / unknown
        (236, 234, 226),  # 1 navigable
        (20, 22, 26),     # 2 obstacle at flight height
        (220, 40, 40),    # 3 coverage target (layout)
        (196, 226, 190),  # 4 start area
        (150, 150, 150),  # 5 free but within the drone radius of an obstacle
    ],
    dtype=torch.uint8,
)


def ground_truth_codes(gt) -> np.ndarray:
    """(X, Y) uint8 codes of a :class:`~gleam_ms.core.scene.SceneGroundTruth` for :data:`GT_PALETTE`."""
    codes = np.zeros(gt.occupancy.shape, np.uint8)
    codes[gt.navigable] = 1
    codes[gt.start_area] = 4
    # free cells next to the navigable space (clearance band): inside the building, not navigable
    from scipy import ndimage

    band = ndimage.binary_dilation(gt.navigable, iterations=max(1, int(round(0.1 / gt.cell_size_m))))
    codes[band & ~gt.navigable & ~gt.occupancy] = 5
    codes[gt.occupancy] = 2
    codes[gt.layout] = 3
    return codes


def ground_truth_panel(gt, view: vis.TopDownView) -> torch.Tensor:
    """(1, h, w, 3) uint8 picture of the ground truth ``gt`` in the top-down ``view`` (one env)."""
    codes = torch.from_numpy(ground_truth_codes(gt))[None]
    origin = torch.as_tensor(np.asarray(gt.origin_xy, np.float32))[None]
    one = vis.TopDownView(view.centre_xy[:1].cpu(), view.half_height_m[:1].cpu(), view.width, view.height)
    sampled = vis.map_in_view(codes, origin, float(gt.cell_size_m), one, outside=0)
    return vis.map_codes_to_rgb(sampled, GT_PALETTE).contiguous()


def _describe(scene) -> list[tuple[str, tuple]]:
    meta = scene.geometry.metadata or {}
    runs = [(scene.name, vis.COLORS["text"])]
    if "num_rooms" in meta:
        runs.append((f"{meta['num_rooms']} rooms", vis.COLORS["text_dim"]))
    if "floor_area_m2" in meta:
        runs.append((f"{meta['floor_area_m2']:.0f} m2", vis.COLORS["text_dim"]))
    if "ceiling_height_m" in meta:
        runs.append((f"ceiling {meta['ceiling_height_m']:.2f} m", vis.COLORS["text_dim"]))
    lo, hi = scene.geometry.bounds[0], scene.geometry.bounds[1]
    runs.append((f"{hi[0] - lo[0]:.1f} x {hi[1] - lo[1]:.1f} m", vis.COLORS["text_dim"]))
    runs.append((f"layout {int(scene.ground_truth.layout.sum())} cells", (230, 110, 110)))
    return runs


def scene_picture(base) -> np.ndarray:
    """(H, W, 3) uint8 preview of env 0 of an unwrapped, reset GleamExploreEnv."""
    bev = base.renderer.render_birdseye(show_drone=False)[:1].cpu()
    view = base.renderer.birdseye_view
    scene = base._scene(base.scene_idxs[0])
    gt_panel = ground_truth_panel(scene.ground_truth, view)
    s = bev.shape[1]
    vis.label_panel(bev, "bird's-eye (ceiling cut away)", font_size=max(10, s // 36))
    vis.label_panel(gt_panel, "ground truth at flight height", font_size=max(10, s // 36))
    body = torch.cat([bev, gt_panel], 2)
    header = vis.text_image([_describe(scene)], max(24, s // 16), body.shape[2])
    return torch.cat([header, body], 1)[0].numpy()


def _contact_sheet(images: Sequence[np.ndarray], names: Sequence[str], thumb: int = 256) -> np.ndarray:
    cols = min(4, len(images))
    rows = int(math.ceil(len(images) / cols))
    label_h = 20
    sheet = np.zeros((rows * (thumb + label_h), cols * thumb, 3), np.uint8)
    sheet[:] = vis.COLORS["background"]
    for k, (img, name) in enumerate(zip(images, names)):
        t = vis.fit_image(torch.from_numpy(img)[None], thumb, thumb, mode="area")[0].numpy()
        label = vis.text_image([[(name, vis.COLORS["text"])]], label_h, thumb, font_size=12)[0].numpy()
        r, c = divmod(k, cols)
        y = r * (thumb + label_h)
        sheet[y:y + label_h, c * thumb:(c + 1) * thumb] = label
        sheet[y + label_h:y + label_h + thumb, c * thumb:(c + 1) * thumb] = t
    return sheet


def preview(spec, out: str, size: int = 640, max_scenes: Optional[int] = None, sheet: bool = False,
            shader: str = "minimal", env=None) -> list[Path]:
    """Write one picture per scene of ``spec`` into ``out``; returns the files written."""
    import gymnasium as gym
    import imageio.v2 as imageio

    import gleam_ms

    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    own = env is None
    if own:
        env = gym.make(gleam_ms.ENV_ID, scenes=spec, render_backend="cpu", render_mode="rgb_array",
                       camera_width=64, camera_height=64,  # the depth cameras are not in the pictures
                       human_render_camera_configs=dict(width=size, height=size, shader_pack=shader))
    base = env.unwrapped
    n = len(base.scene_sources) if max_scenes is None else min(max_scenes, len(base.scene_sources))
    written, bevs, names = [], [], []
    try:
        for i in range(n):
            env.reset(seed=0, options=dict(reconfigure=True, build_config_idxs=[i]))
            picture = scene_picture(base)
            name = base._scene(base.scene_idxs[0]).name
            path = out_dir / f"{name}.png"
            imageio.imwrite(path, picture)
            written.append(path)
            log.info("[%d/%d] %s", i + 1, n, path)
            if sheet:
                bevs.append(base.renderer.render_birdseye(show_drone=False)[0].cpu().numpy())
                names.append(name)
        if sheet and bevs:
            path = out_dir / "sheet.png"
            imageio.imwrite(path, _contact_sheet(bevs, names))
            written.append(path)
            log.info("%s", path)
    finally:
        if own:
            env.close()
    return written


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m gleam_ms.tools.preview", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help='scene spec, e.g. "procthor-4-room:test", "procthor-12-room-5", a mesh or a folder')
    p.add_argument("--out", default="previews", help="output folder")
    p.add_argument("--size", type=int, default=640, help="bird's-eye edge in pixels")
    p.add_argument("--max-scenes", type=int, default=None)
    p.add_argument("--sheet", action="store_true", help="also write a contact sheet of all scenes")
    p.add_argument("--shader", default="minimal", choices=["minimal", "default"])
    args = p.parse_args(argv)
    configure_logging()
    torch.set_num_threads(1)
    preview(args.spec, args.out, size=args.size, max_scenes=args.max_scenes, sheet=args.sheet, shader=args.shader)


if __name__ == "__main__":
    main()
