"""Presentation: what the task and the tools show people, not what they compute.

:mod:`gleam_ms.presentation.drawing` composes video frames and pictures (colours, markers, text, the frame
layout) in batched torch, with matplotlib's colour maps and fonts. It sits above the ops and the scene builders
and below the task that renders with it; nothing here feeds back into observations or rewards.
"""
