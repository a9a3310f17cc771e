"""Every repository path and ``gleam_ms`` module the docs cite exists (README.md, docs/*.md, checkpoints/MODEL_CARD.md).

The rule, applied to every line of each page (prose, inline code and fenced blocks alike):

* A *path* is a word (split at white space, backticks, brackets, quotes and ``=``) containing ``/`` whose first
  component is a top-level entry of ``git ls-files`` (``gleam_ms/``, ``tasks/``, ``results/``, ``docs/``, ...);
  it must exist under the repository root. Words of any other first component (``runs/``, ``outputs/``,
  ``/tmp``, ``~/``, URLs, another repository's ``ManiSkill/...``, an old commit's ``8261860:results/noise``)
  are not checked, nor are placeholders (a word with ``< > { } * $`` or ``...``) or what a command writes (the
  word after an ``--*out`` option or ``>``). Trailing punctuation, ``#anchor`` and ``:LINE``/``:A-B`` are dropped.
* A *link* ``[text](target)`` with a relative target must exist from the page's own folder (``#anchor`` dropped).
* A *module* is a dotted name ``gleam_ms.a.b``, maybe followed by an attribute (``gleam_ms.a.b.Name``,
  ``gleam_ms.a.b:name``): its longest prefix that is a module file, laid out as pyproject's package-dir says
  (``gleam_ms.tasks`` is ``tasks/``; no import, so a package that does not import still resolves), is the module,
  and the rest must be an attribute of it: by import, or where the import fails by a ``def``, ``class``,
  assignment or ``from ... import`` of that name in its source. ``python -m gleam_ms.x`` must also be runnable:
  a module, or a package with a ``__main__.py``.
"""

from __future__ import annotations

import functools
import importlib
import re
import subprocess
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "checkpoints" / "MODEL_CARD.md"]
TOP_LEVEL = frozenset(line.split("/")[0] for line in subprocess.run(
    ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.splitlines())
PACKAGE_DIRS = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]

WORD = re.compile(r"[^\s`()\[\]\"'=]+")
STRIP = ",;:.!?|"
LINE_SUFFIX = re.compile(r":\d+(?:-\d+)?$")
PLACEHOLDER = re.compile(r"[<>{}*$]|\.\.\.|…")
LINK = re.compile(r"\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
MODULE = re.compile(r"(?<![\w.])gleam_ms(?:\.[A-Za-z_]\w*)+(?::[A-Za-z_]\w*)?")
OUTPUT = re.compile(r"--[\w-]*out$|>>?$")  # the option or redirection before a path the command writes
RUN_MODULE = re.compile(r"-m\s+(?P<name>gleam_ms(?:\.[A-Za-z_]\w*)*)")


def cited_paths(line: str) -> list[str]:
    """The repository paths a line names (see the module docstring)."""
    paths, words = [], WORD.findall(line)
    for before, word in zip(["", *words], words):
        word = LINE_SUFFIX.sub("", word.split("#")[0].strip(STRIP)).strip(STRIP).removeprefix("./")
        if OUTPUT.match(before) or PLACEHOLDER.search(word):
            continue
        if "/" in word and word.split("/")[0] in TOP_LEVEL:
            paths.append(word)
    return paths


def module_file(name: str) -> Path | None:
    """The source file of module or package ``name``, laid out as pyproject's package-dir says (no import)."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        if (base := PACKAGE_DIRS.get(".".join(parts[:cut]))) is not None:
            folder = REPO.joinpath(base, *parts[cut:])
            return next((f for f in (folder / "__init__.py", folder.with_suffix(".py")) if f.is_file()), None)
    return None


@functools.lru_cache(maxsize=None)
def module_problem(citation: str) -> str | None:
    """None if ``citation`` names an existing module or module attribute, else what is wrong."""
    parts = citation.replace(":", ".").split(".")
    cut = next(cut for cut in range(len(parts), 0, -1) if module_file(".".join(parts[:cut])))
    module, attrs = ".".join(parts[:cut]), parts[cut:]
    if not attrs:
        return None
    try:
        obj = importlib.import_module(module)
    except Exception:  # cannot import here: look for the first name's definition in the source
        source = module_file(module).read_text()
        name = attrs[0]
        if re.search(rf"^\s*(?:async\s+)?(?:def|class)\s+{name}\b|^{name}\s*[:=]|^\s*from .*import.*\b{name}\b",
                     source, re.M):
            return None
        return f"neither a module nor an attribute of {module}"
    for attr in attrs:
        if not hasattr(obj, attr):
            return f"neither a module nor an attribute of {module}"
        obj = getattr(obj, attr)
    return None


def check_text(text: str, page: str) -> list[str]:
    """Every citation of ``text`` (the page at repository path ``page``) that does not exist, as 'page:line: ...'."""
    problems = []
    folder = (REPO / page).parent
    for number, line in enumerate(text.split("\n"), start=1):
        where = f"{page}:{number}"
        for path in cited_paths(LINK.sub("]", line)):  # a link's target is checked as a link
            if not (REPO / path).exists():
                problems.append(f"{where}: path {path} does not exist")
        for match in LINK.finditer(line):
            target = match["target"].split("#")[0]
            if target and not re.match(r"[a-z][a-z0-9+.-]*:", target) and not (folder / target).exists():
                problems.append(f"{where}: link {match['target']} does not exist")
        for match in MODULE.finditer(line):
            problem = module_problem(match[0])
            if problem:
                problems.append(f"{where}: module {match[0]}: {problem}")
        for match in RUN_MODULE.finditer(line):
            source = module_file(match["name"])
            if source is not None and source.name == "__init__.py" and not (source.parent / "__main__.py").is_file():
                problems.append(f"{where}: python -m {match['name']}: a package without __main__")
    return problems


def test_every_cited_path_and_module_exists():
    problems = [p for page in PAGES for p in check_text(page.read_text(), page.relative_to(REPO).as_posix())]
    assert not problems, f"{len(problems)} stale citations:\n" + "\n".join(problems)


def test_the_checker_reports_what_does_not_exist():
    text = "\n".join([
        "See `gleam_ms/ops/no_such_file.py` and [there](no_such_page.md#part), run `python -m gleam_ms.no_such`.",
        "`python -m gleam_ms.ops` cannot run: a package without `__main__.py`.",
        "`gleam_ms.ops.mapping.no_such_function` is gone; `tasks/explore.py`, [ok](evaluation.md#x) exist.",
        "Not repository paths: `runs/<name>/`, `results/**/summary.json`, `/tmp/x/y`, `out/bench/a.txt`, and",
        "`python -m gleam_ms.evaluate --out results/new_run --table-out=docs/new.md > results/new.log` writes.",
    ])
    problems = check_text(text, "docs/synthetic.md")
    assert problems == [
        "docs/synthetic.md:1: path gleam_ms/ops/no_such_file.py does not exist",
        "docs/synthetic.md:1: link no_such_page.md#part does not exist",
        "docs/synthetic.md:1: module gleam_ms.no_such: neither a module nor an attribute of gleam_ms",
        "docs/synthetic.md:2: python -m gleam_ms.ops: a package without __main__",
        "docs/synthetic.md:3: module gleam_ms.ops.mapping.no_such_function: "
        "neither a module nor an attribute of gleam_ms.ops.mapping",
    ], "\n".join(problems)
