"""The simulator-free explorer core: map, pose belief, planner and coverage over one episode state, on torch alone.

=====================  ===================================================================
module                 owns
=====================  ===================================================================
``state``              :class:`EpisodeState`, the per-env episode buffers every part shares
``frame``              :class:`EnvMapFrame`, the global maps' origin, shape and cell size
``mapper``             :class:`Mapper`, the 2D occupancy maps and their codes
``belief``             :class:`PoseBelief`, the true versus believed pose (pose noise)
``planner``            :class:`Planner`, traversable cells, reachability, paths, the task's move
``coverage``           :class:`Coverage`, 2D layout and 3D surface coverage, success, stagnation
``core``               :class:`Explorer`, which composes them: reset, move, integrate a keyframe
``view``               :class:`ExplorerView`, what a policy may read; the privileged handle
=====================  ===================================================================

Nothing here imports SAPIEN or ManiSkill (``tests/test_explorer_core.py`` runs it with both blocked).
"""

from gleam_ms.explorer.belief import PoseBelief
from gleam_ms.explorer.core import Explorer, KeyframeRays
from gleam_ms.explorer.coverage import Coverage
from gleam_ms.explorer.frame import EnvMapFrame
from gleam_ms.explorer.mapper import Mapper
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M, Planner
from gleam_ms.explorer.state import EpisodeState
from gleam_ms.explorer.view import (ExplorerView, PolicyHost, PrivilegedAccessError, PrivilegedInputs, ViewHost,
                                    as_view)

__all__ = ["Coverage", "EnvMapFrame", "EpisodeState", "Explorer", "ExplorerView", "KeyframeRays", "Mapper",
           "Planner", "PolicyHost", "PoseBelief", "PrivilegedAccessError", "PrivilegedInputs",
           "SAFE_EXTRA_CLEARANCE_M", "ViewHost", "as_view"]
