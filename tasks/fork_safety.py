"""Forked worker processes of ``GLEAM-Explore-v0`` must not inherit torch's OpenMP thread team.

gymnasium's ``AsyncVectorEnv`` (``gym.make_vec(..., vectorization_mode="async")``) builds one env in the parent
to read its spaces and then starts its workers with the platform's default start method, ``fork`` on Linux.
Building the env runs multi-threaded torch ops (the map and coverage buffers), which starts libgomp's thread
team in the parent. A forked child inherits that team's state but none of its threads, so its first parallel
torch op waits forever at the team barrier (``gomp_team_barrier_wait_end``): the worker hangs in env creation
with no error.

:func:`install` registers an after-fork hook that sets the child's torch to one intra-op thread. ATen then
runs every op inline and never enters an OpenMP region, so the child neither hangs nor oversubscribes the
cores its siblings share. Processes started with ``spawn`` or ``forkserver`` are fresh interpreters and are
not touched.
"""

from __future__ import annotations

import os

import torch

__all__ = ["install"]

_installed = False


def _one_thread_in_child() -> None:
    torch.set_num_threads(1)


def install() -> None:
    """Register the after-fork hook once per process (importing :mod:`gleam_ms.tasks` calls this)."""
    global _installed
    if not _installed and os.name == "posix":  # Windows has no fork
        os.register_at_fork(after_in_child=_one_thread_in_child)
        _installed = True
