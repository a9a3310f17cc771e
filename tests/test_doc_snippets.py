"""Every code snippet of README.md and docs/*.md runs, from a folder outside the repository.

Python snippets run as they are, each in a fresh interpreter whose working folder is a temporary one; a
prelude makes ``gym.make("GLEAM-Explore-v0", ...)`` cheap (32 x 32 cameras, 2 keyframes), the only change.
Shell snippets are long runs, machine set-up or checkout commands: each must say why it is not run, with
``<!-- snippet: skip: REASON -->`` on the line above its fence, so that a new snippet is either run or excused.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^(?P<indent> *)```(?P<lang>[\w+-]*)\s*$")
SKIP = re.compile(r"<!-- snippet: skip: (?P<reason>.+\S) -->")
RUN_LANGS = {"python": "python", "bash": "shell", "sh": "shell", "shell": "shell"}

TINY = textwrap.dedent("""
    import gymnasium as _gym
    _make = _gym.make
    def _tiny_make(env_id, *args, **kwargs):
        if "GLEAM-Explore-v0" in str(env_id):
            kwargs.setdefault("camera_width", 32)
            kwargs.setdefault("camera_height", 32)
            kwargs.setdefault("max_episode_steps", 2)
        return _make(env_id, *args, **kwargs)
    _gym.make = _tiny_make
""")


def snippets() -> list:
    """(page, line, language, code, skip reason or None) of every fenced block."""
    found = []
    for page in PAGES:
        lines = page.read_text().split("\n")
        i = 0
        while i < len(lines):
            match = FENCE.match(lines[i])
            if not match or not match["lang"]:
                i += 1
                continue
            start, indent = i, len(match["indent"])
            i += 1
            body = []
            while i < len(lines) and lines[i].strip() != "```":
                body.append(lines[i][indent:])
                i += 1
            above = lines[start - 1] if start else ""
            skip = SKIP.search(above)
            found.append((page.relative_to(REPO).as_posix(), start + 1, match["lang"], "\n".join(body),
                          skip["reason"] if skip else None))
            i += 1
    return found


SNIPPETS = [s for s in snippets() if s[2] in RUN_LANGS]


def test_every_shell_snippet_is_run_or_says_why_not():
    unexplained = [f"{page}:{line}" for page, line, lang, _, reason in SNIPPETS
                   if RUN_LANGS[lang] == "shell" and reason is None]
    assert not unexplained, f"shell snippets without a '<!-- snippet: skip: REASON -->' line: {unexplained}"


PYTHON_SNIPPETS = [(p, n, c) for p, n, lang, c, r in SNIPPETS if RUN_LANGS[lang] == "python" and r is None]


@pytest.mark.render
@pytest.mark.slow  # ~15 s a snippet on 2 busy cores (a fresh interpreter and env each)
@pytest.mark.parametrize("page,line,code", PYTHON_SNIPPETS, ids=[f"{p}:{n}" for p, n, _ in PYTHON_SNIPPETS])
def test_python_snippet_runs_outside_the_repository(page, line, code, tmp_path):
    script = tmp_path / "snippet.py"
    script.write_text(TINY + "\n" + code + "\n")
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, f"{page}:{line} failed:\n{result.stderr[-3000:]}"
