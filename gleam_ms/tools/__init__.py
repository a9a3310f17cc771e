"""Tools around the task: the scene check (oracle sweep), scene previews, plots, the renderer check and video
layouts. Frame drawing itself is :mod:`gleam_ms.presentation.drawing`, below the task that renders with it."""
