"""The scale tables: means ± standard errors, milestones, paired gaps and the share of FBE's gap to the oracle, each
checked against a direct computation on hand-made result folders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gleam_ms.evaluation.result_folder import ResultFolder
from gleam_ms.evaluation.scale_tables import milestones, scale_table
from gleam_ms.evaluation.table_kinds import TABLE_KINDS

SCENES = [("procthor-4-room-1", "procthor-4-room"), ("procthor-4-room-2", "procthor-4-room"),
          ("diverse-offices-1", "diverse-offices"), ("awkward-l-loft", "awkward")]


def _folder(policy: str, cov3d, auc, ends, curves=None) -> ResultFolder:
    episodes = [dict(scene=s, group=g, scene_index=i, episode=0, coverage_3d=c, coverage_2d=c + 0.05, auc=a,
                     end_reason=e)
                for i, ((s, g), c, a, e) in enumerate(zip(SCENES, cov3d, auc, ends))]
    curves = curves or {(s, 0): np.linspace(0.1, c, 51) for (s, _), c in zip(SCENES, cov3d)}
    summary = {"settings": {"policy": policy}, "resolved_config": {"success_coverage": 0.9}}
    return ResultFolder(f"results/x/{policy}", summary, episodes, curves)


FBE = _folder("fbe", [0.80, 0.70, 0.50, 0.40], [0.60, 0.50, 0.30, 0.30], ["success", "stagnation", "budget", "budget"])
ORACLE = _folder("oracle", [0.95, 0.92, 0.90, 0.85], [0.90, 0.85, 0.70, 0.70], ["success"] * 4)
POLICY = _folder("gleam", [0.85, 0.80, 0.60, 0.40], [0.70, 0.60, 0.40, 0.35], ["success", "success", "collision",
                                                                              "budget"])


def _cells(table: str, label: str) -> list[str]:
    line = next(ln for ln in table.splitlines() if ln.startswith(f"| {label}"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_scale_table_numbers_match_a_direct_computation():
    table = scale_table([("FBE", FBE), ("Oracle", ORACLE), ("GLEAM", POLICY)])
    row = _cells(table, "GLEAM")
    cov = np.array([0.85, 0.80, 0.60, 0.40])
    assert row[1:3] == ["4", "4"]
    assert row[3] == f"{100 * cov.mean():.1f} ± {100 * cov.std(ddof=1) / 2:.1f}"
    diff = cov - np.array([0.80, 0.70, 0.50, 0.40])
    assert row[10] == f"{100 * diff.mean():+.1f} ± {100 * diff.std(ddof=1) / 2:.1f}"
    fbe, oracle = np.mean([0.80, 0.70, 0.50, 0.40]), np.mean([0.95, 0.92, 0.90, 0.85])
    auc = (np.mean([0.70, 0.60, 0.40, 0.35]) - 0.425) / (np.mean([0.90, 0.85, 0.70, 0.70]) - 0.425)
    assert row[12] == f"{100 * (cov.mean() - fbe) / (oracle - fbe):.0f}% / {100 * auc:.0f}%"
    assert row[13] == "2 / 0 / 1 / 0 / 1"
    # The oracle is the bound, labelled privileged whatever the marker called it; FBE has no gap to itself.
    oracle_row = _cells(table, "Oracle")
    assert "privileged" in oracle_row[0] and oracle_row[12] == "(bound)"
    assert _cells(table, "FBE")[10] == "-"


def test_milestones_read_the_curves():
    at, to_success, reached = milestones(ORACLE, 0.9)
    curves = [np.linspace(0.1, c, 51) for c in (0.95, 0.92, 0.90, 0.85)]
    assert at == pytest.approx([np.mean([c[k] for c in curves]) for k in (10, 20, 30)])
    firsts = [int(np.argmax(c >= 0.9 - 1e-9)) for c in curves if (c >= 0.9 - 1e-9).any()]
    assert reached == 3 and to_success == pytest.approx(np.mean(firsts))


def test_subsets_split_procedural_from_awkward_and_add_up():
    rows = [("FBE", FBE), ("Oracle", ORACLE), ("GLEAM", POLICY)]
    procedural = _cells(TABLE_KINDS["scale_procedural"](rows), "GLEAM")
    awkward = _cells(TABLE_KINDS["scale_awkward"](rows), "GLEAM")
    assert procedural[1] == "2" and awkward[1] == "2"
    assert procedural[3].startswith(f"{100 * np.mean([0.85, 0.80]):.1f}")
    assert awkward[3].startswith(f"{100 * np.mean([0.60, 0.40]):.1f}")
    assert math.isclose(float(procedural[3].split()[0]) + float(awkward[3].split()[0]),
                        2 * float(_cells(TABLE_KINDS["scale"](rows), "GLEAM")[3].split()[0]), abs_tol=0.11)
