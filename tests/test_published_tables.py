"""Published tables are generated from committed result folders: the pages' marker blocks match their folders,
the folders hold the files behind them, and the generator reads, checks and rewrites marker blocks correctly."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gleam_ms.evaluation.machine import read_code_version
from gleam_ms.evaluation.page_markers import parse_table_spec, table_specs
from gleam_ms.evaluation.publish import DEFAULT_DOCS, main, page_differences, referenced_folders, render_page
from gleam_ms.evaluation.result_folder import PUBLISHED_FILES

REPO = Path(__file__).resolve().parents[1]
COMMIT_A, COMMIT_B = "a" * 40, "b" * 40


def _pages() -> list[Path]:
    """Every Markdown page of the project that may carry generated tables."""
    pages = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md")), *sorted((REPO / "checkpoints").glob("*.md"))]
    return [p for p in pages if p.is_file()]


# ---------------------------------------------------------------------------------------------------------------
# the project's own pages and result folders
# ---------------------------------------------------------------------------------------------------------------


def test_every_generated_table_matches_its_committed_result_folder():
    for page in _pages():
        assert page_differences(page, REPO) == [], f"run python -m gleam_ms.evaluation.publish {page.relative_to(REPO)}"
        for folder in referenced_folders(page):
            for name in PUBLISHED_FILES:
                assert (REPO / folder / name).is_file(), f"{page.name} names {folder}, which lacks {name}"


def _committed_summaries() -> list[str]:
    """``results/**/summary.json`` in git (a run still writing its folder is not published yet)."""
    listed = subprocess.run(["git", "-C", str(REPO), "ls-files", "--", "results"], capture_output=True, text=True)
    if listed.returncode != 0:  # not a git checkout: every folder present counts
        return [str(p.relative_to(REPO)) for p in sorted((REPO / "results").rglob("summary.json"))]
    return [p for p in listed.stdout.splitlines() if p.endswith("/summary.json")]


def test_every_committed_result_folder_backs_a_published_table():
    summaries = _committed_summaries()
    named = set().union(*(referenced_folders(p) for p in _pages()))
    for summary in summaries:
        folder = str(Path(summary).parent)
        assert folder in named, f"{folder} is committed but no page's <!-- table:... --> marker names it"
    if summaries:  # once results are committed, the two pages with result tables are generated from them
        for doc in DEFAULT_DOCS:
            assert table_specs((REPO / doc).read_text(), doc), f"{doc} has no <!-- table:... --> block"


# ---------------------------------------------------------------------------------------------------------------
# marker parsing
# ---------------------------------------------------------------------------------------------------------------


def test_table_markers_parse_kind_folders_labels_and_head():
    spec = parse_table_spec('short results/random results/ppo="PPO, sampled (`--stochastic`)" '
                            'head="noise (FBE)" results/fbe=FBE', "page.md:3")
    assert spec.kind == "short" and spec.folders == ("results/random", "results/ppo", "results/fbe")
    assert spec.labels == (None, "PPO, sampled (`--stochastic`)", "FBE") and spec.head == "noise (FBE)"
    with pytest.raises(ValueError, match="kinds: main, details"):
        parse_table_spec("mian results/fbe", "page.md:3")
    with pytest.raises(ValueError, match="neither head=TEXT nor a result folder"):
        parse_table_spec("main fbe", "page.md:3")
    with pytest.raises(ValueError, match="names no result folder"):
        parse_table_spec("main", "page.md:3")
    with pytest.raises(ValueError, match="quote labels"):
        parse_table_spec('main "results/fbe=FBE', "page.md:3")


# ---------------------------------------------------------------------------------------------------------------
# pages built from real result folders (two policies on the two-room scene)
# ---------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def results_root(tmp_path_factory):
    """A repository-like root with results/random and results/fbe, evaluated for real, both on one clean
    commit (the git fields are set here: the test run's own work tree may have any state)."""
    from gleam_ms.evaluate import EvalSettings, evaluate
    from test_policies import TWO_ROOMS, make_test_env

    root = tmp_path_factory.mktemp("published")
    env = make_test_env(scenes=[TWO_ROOMS])
    try:
        for policy in ("random", "fbe"):
            evaluate(EvalSettings(policy=policy, scenes="two-room", episodes_per_scene=2, budget=3, max_scenes=1,
                                  out=str(root / "results" / policy), progress=False,
                                  config={"camera_width": 64, "camera_height": 64,
                                          "success_coverage": 1.0}), env=env)
    finally:
        env.close()
    for policy in ("random", "fbe"):
        _edit_summary(root / "results" / policy, git_commit=COMMIT_A, git_commit_date="2026-01-02", git_dirty=False,
                      git_dirty_files=[])
    return root


@pytest.fixture
def root(results_root, tmp_path):
    """A private copy of the folders, free to tamper with."""
    shutil.copytree(results_root / "results", tmp_path / "results")
    return tmp_path


def _edit_summary(folder: Path, **fields) -> None:
    path = folder / "summary.json"
    summary = json.loads(path.read_text())
    summary.update(fields)
    path.write_text(json.dumps(summary))


def _column(folder: Path, name: str) -> np.ndarray:
    """A column of episodes.csv read with the csv module (independent of the evaluator's reader)."""
    with open(folder / "episodes.csv", newline="") as f:
        return np.asarray([float(r[name]) for r in csv.DictReader(f)])


PAGE = """# Results

<!-- code-version --><!-- /code-version -->

Prose stays as it is.

<!-- table:main results/random results/fbe=FBE -->
<!-- /table -->

<!-- table:short results/random="Random | uniform" results/fbe=FBE -->
| stale |
<!-- /table -->

<!-- table:endings head=method results/fbe -->
<!-- /table -->

The end.
"""


@pytest.mark.render
def test_a_page_is_rebuilt_from_its_folders_keeping_its_prose(root):
    page = render_page(PAGE, "page.md", root)
    assert page.startswith("# Results\n\n<!-- code-version -->") and page.endswith("<!-- /table -->\n\nThe end.\n")
    assert "Prose stays as it is.\n\n<!-- table:main results/random results/fbe=FBE -->\n| Exploration policy |" in page
    assert "| stale |" not in page
    assert "<!-- code-version -->\nEvery row of the generated tables on this page comes from commit `aaaaaaaaaa` " \
           "(2026-01-02) (" in page and "uncommitted" not in page
    inline = render_page(PAGE.replace("<!-- code-version -->", "Version: <!-- code-version -->"), "page.md", root)
    assert "Version: <!-- code-version -->Every row" in inline  # inside a paragraph it stays inline
    # numbers from the CSV rows themselves (means of the episodes)
    for folder, label in (("random", r"Random \| uniform"), ("fbe", "FBE")):
        cov2, cov3, auc, chamfer = (_column(root / "results" / folder, c)
                                    for c in ("coverage_2d", "coverage_3d", "auc", "chamfer"))
        assert (f"| {label} | {100 * cov2.mean():.1f}% | {100 * cov3.mean():.1f}% | {100 * auc.mean():.1f}% | "
                f"{chamfer.mean():.2f} m |") in page
    fbe_cov = _column(root / "results" / "fbe", "coverage").mean()
    assert f"| FBE | {100 * fbe_cov:.2f}% |" in page  # main table
    with open(root / "results" / "fbe" / "episodes.csv", newline="") as f:
        reasons = [r["end_reason"] for r in csv.DictReader(f)]
    assert f"| method | episodes | budget |" in page
    assert f"| FBE | {len(reasons)} | {reasons.count('budget')} | {reasons.count('collision')} |" in page
    assert render_page(page, "page.md", root) == page  # rebuilding a rebuilt page changes nothing


@pytest.mark.render
def test_check_mode_reports_a_table_that_differs_and_the_command_rewrites_it(root, capsys):
    doc = root / "page.md"
    doc.write_text(PAGE)
    assert main([str(doc), "--root", str(root)]) == 0
    built = doc.read_text()
    assert page_differences(doc, root) == [] and main([str(doc), "--root", str(root), "--check"]) == 0
    cov = _column(root / "results" / "fbe", "coverage").mean()
    right = f"| FBE | {100 * cov:.2f}% |"
    doc.write_text(built.replace(right, "| FBE | 99.99% |"))
    capsys.readouterr()
    assert main([str(doc), "--root", str(root), "--check"]) == 1
    err = capsys.readouterr().err
    # the block's line in the built page (the version sentence takes two lines above it)
    assert "page.md:9: this block differs" in err and "-| FBE | 99.99% |" in err and f"+{right}" in err
    assert "1 block(s) differ" in err
    assert doc.read_text() != built  # --check wrote nothing
    # a folder whose numbers changed is caught the same way
    doc.write_text(built)
    rows = (root / "results" / "random" / "episodes.csv").read_text().splitlines()
    (root / "results" / "random" / "episodes.csv").write_text("\n".join(rows[:-1]) + "\n")
    with pytest.raises(ValueError, match="episodes.csv holds 1 episodes, summary.json says 2"):
        page_differences(doc, root)


@pytest.mark.render
def test_rows_from_several_commits_or_a_dirty_tree_need_the_page_to_allow_them(root):
    _edit_summary(root / "results" / "fbe", git_commit=COMMIT_B)
    with pytest.raises(ValueError, match="2 code versions .*aaaaaaaaaa.*results/random.*bbbbbbbbbb.*results/fbe"):
        render_page(PAGE, "page.md", root)
    page = render_page(PAGE, "page.md", root, frozenset({"allow-mixed"}))
    assert "<!-- code-version allow-mixed -->\nThe rows of the generated tables on this page come from 2 code " \
           "versions" in page
    assert render_page(page, "page.md", root) == page  # the page records what it allows: --check passes

    _edit_summary(root / "results" / "fbe", git_commit=COMMIT_A, git_dirty=True,
                  git_dirty_files=["gleam_ms/ops/mapping.py"])
    with pytest.raises(ValueError, match="code versions"):  # a dirty run is another code version
        render_page(PAGE, "page.md", root)
    _edit_summary(root / "results" / "random", git_dirty=True, git_dirty_files=["gleam_ms/ops/mapping.py"])
    with pytest.raises(ValueError, match="results/random, results/fbe ran with uncommitted code changes"):
        render_page(PAGE, "page.md", root)
    page = render_page(PAGE, "page.md", root, frozenset({"allow-dirty"}))
    assert "commit `aaaaaaaaaa` (2026-01-02) with uncommitted changes to `gleam_ms/ops/mapping.py`" in page

    _edit_summary(root / "results" / "random", git_commit=None)  # written before commits were recorded
    with pytest.raises(ValueError, match="results/random record no git_commit"):
        render_page(PAGE, "page.md", root, frozenset({"allow-dirty"}))


@pytest.mark.render
def test_folders_that_cannot_back_a_table_are_refused_with_the_reason(root):
    (root / "results" / "fbe" / "starts.json").unlink()
    with pytest.raises(FileNotFoundError, match="results/fbe lacks starts.json"):
        render_page(PAGE, "page.md", root)
    shutil.copy(root / "results" / "random" / "starts.json", root / "results" / "fbe" / "starts.json")

    _edit_summary(root / "results" / "fbe", complete=False)
    with pytest.raises(ValueError, match="results/fbe is an incomplete run"):
        render_page(PAGE, "page.md", root)
    _edit_summary(root / "results" / "fbe", complete=True)

    original = (root / "results" / "fbe" / "summary.json").read_text()
    summary = json.loads(original)
    summary["overall"]["coverage"]["mean"] += 0.01  # hand-edited numbers
    (root / "results" / "fbe" / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ValueError, match="overall.coverage mean .* episodes.csv gives"):
        render_page(PAGE, "page.md", root)
    (root / "results" / "fbe" / "summary.json").write_text(original)

    starts = json.loads((root / "results" / "fbe" / "starts.json").read_text())
    scene = next(iter(starts["scenes"]))
    starts["scenes"][scene][0][0] += 0.5
    (root / "results" / "fbe" / "starts.json").write_text(json.dumps(starts))
    with pytest.raises(ValueError, match=f"episode {scene}#0 started at"):
        render_page(PAGE, "page.md", root)


@pytest.mark.render
def test_rows_of_one_table_must_share_their_start_poses(root):
    # the same episodes from other starts: an honest folder (its starts.json agrees with its rows), but not
    # comparable with the others
    folder = root / "results" / "fbe"
    with open(folder / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["start_x"] = f"{float(r['start_x']) + 0.25:.6g}"
    with open(folder / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    starts = json.loads((folder / "starts.json").read_text())
    for poses in starts["scenes"].values():
        for pose in poses:
            pose[0] = float(f"{pose[0] + 0.25:.6g}")
    (folder / "starts.json").write_text(json.dumps(starts))
    with pytest.raises(ValueError, match="page.md:7: results/fbe and results/random start episode .* from "
                                         "different poses"):
        render_page(PAGE, "page.md", root)


def test_page_level_marker_errors():
    with pytest.raises(ValueError, match="has 0 <!-- code-version --> blocks"):
        render_page("<!-- table:main results/x -->\n<!-- /table -->\n", "page.md", Path("/nonexistent"))
    with pytest.raises(ValueError, match="no <!-- table:... --> block to state it for"):
        render_page("<!-- code-version --><!-- /code-version -->\n", "page.md", Path("/nonexistent"))
    assert render_page("no markers\n", "page.md", Path("/nonexistent")) == "no markers\n"


def test_markers_shown_as_code_are_not_blocks():
    page = ("Write `<!-- table:main results/x -->` ... `<!-- /table -->` and `<!-- code-version -->`.\n\n"
            "```markdown\n<!-- table:short results/x -->\n| a |\n<!-- /table -->\n```\n\n"
            "~~~\n<!-- code-version --><!-- /code-version -->\n~~~\n")
    assert table_specs(page, "page.md") == [] and render_page(page, "page.md", Path("/nonexistent")) == page
    block = "<!-- table:short results/x -->\n| a |\n<!-- /table -->\n"
    assert [spec.folders for _, spec in table_specs(page + block, "page.md")] == [("results/x",)]


def test_the_command_reports_bad_input_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "gleam_ms.evaluation.publish", str(tmp_path / "missing.md")],
                          capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [done.stderr.strip()] and "missing.md does not exist" in done.stderr


# ---------------------------------------------------------------------------------------------------------------
# the code version recorded with every run
# ---------------------------------------------------------------------------------------------------------------


def test_code_version_names_the_commit_and_uncommitted_code_changes(tmp_path):
    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@example.com",
                               *args], check=True, capture_output=True, text=True).stdout.strip()

    assert read_code_version(tmp_path)["git_commit"] is None  # not a work tree
    git("init", "-q")
    (tmp_path / "gleam_ms").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "gleam_ms" / "m.py").write_text("x = 1\n")
    (tmp_path / "docs" / "a.md").write_text("a\n")
    git("add", ".")
    git("commit", "-q", "-m", "one")
    clean = read_code_version(tmp_path)
    assert clean["git_commit"] == git("rev-parse", "HEAD") and len(clean["git_commit"]) == 40
    assert clean["git_commit_date"] == git("show", "-s", "--format=%cs") and clean["git_dirty"] is False
    (tmp_path / "docs" / "a.md").write_text("b\n")  # docs don't change results
    (tmp_path / "notes.txt").write_text("untracked\n")
    assert read_code_version(tmp_path)["git_dirty"] is False
    (tmp_path / "gleam_ms" / "m.py").write_text("x = 2\n")
    dirty = read_code_version(tmp_path)
    assert dirty["git_dirty"] is True and dirty["git_dirty_files"] == ["gleam_ms/m.py"]
    assert read_code_version(tmp_path / "gleam_ms")["git_commit"] is None  # inside, but not the repository root
