"""The benchmark evaluation's code, one job per module; import it through :mod:`gleam_ms.evaluate`.

* ``settings`` -- :class:`EvalSettings`, validation, the protocol keys ``--resume`` compares.
* ``starts`` -- shared start poses (``starts.json``) and per-episode seeds.
* ``episode_metrics`` -- AUC, Chamfer distances and end reason of one episode.
* ``rollout`` -- one batch of episodes (one per sub-env) from start poses to their ends.
* ``environment`` -- building the eval env, checking a caller's env, skipping scenes that fail to load.
* ``result_files`` -- ``episodes.csv`` / ``curves.csv`` read, append and repair; atomic JSON / text writes.
* ``summary`` -- means and std per metric, overall and per scene group (``summary.json``).
* ``tables`` -- the paper-layout Markdown tables (``table.md``, ``--compare``).
* ``machine`` -- the machine description and code version (git commit) recorded with the results.
* ``publish`` -- the published tables: marker blocks of Markdown pages rebuilt or checked from result folders.
* ``episode_runner`` -- one batch of episodes on one env: scene builds, start poses, seeds, rows.
* ``workers`` -- the Ray workers of ``--workers N`` and the driver loop that hands them whole scenes.
* ``runner`` -- :func:`evaluate`: resume, the in-process loop or the workers, the one result writer.
* ``cli`` -- ``python -m gleam_ms.evaluate``'s flags and ``main``.

Nothing is imported here, so ``import gleam_ms.evaluation.<module>`` loads only what that module needs.
"""
