"""The privileged oracle explorer: its gains are what a keyframe adds, it flies like every policy without ever
colliding, and it refuses a host that has no ground truth in one line."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gleam_ms.cli_errors import run_cli
from gleam_ms.policies import is_privileged, load_policy, policy_names
from gleam_ms.policies.oracle import OraclePolicy
from gleam_ms.policies.oracle_views import ViewSet, view_lattice
from test_policies import START_A, FakeEnv, make_test_env, room_map

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def env():
    env = make_test_env(config=dict(success_coverage=0.9))
    yield env
    env.close()


def _brute_force_gains(env, policy: OraclePolicy) -> np.ndarray:
    """Per viewpoint, the target voxels a real keyframe there adds: fuse one (the task's own keyframe pipeline,
    :meth:`observe_from`), count the task's seen voxels before and after, and restore the episode."""
    base = env.unwrapped
    saved = base.get_state_dict()
    gains = []
    for xy in policy.views[0].xy:
        before = float(base.surface_coverage.coverage()[0]) * float(base.surface_coverage._surface_total[0])
        base.observe_from(torch.as_tensor(xy)[None], torch.zeros(1))
        after = float(base.surface_coverage.coverage()[0]) * float(base.surface_coverage._surface_total[0])
        gains.append(round(after - before))
        base.set_state_dict(saved)
    return np.asarray(gains, np.float64)


def test_gain_of_every_viewpoint_equals_a_brute_force_count(env, tmp_path):
    base = env.unwrapped
    obs, _ = env.reset(seed=0, options={"start_pose": START_A})
    policy = OraclePolicy(cache_dir=str(tmp_path), seed=0)
    policy.reset(base)
    assert policy.views[0].num_views > 100  # the two rooms on a 0.5 m lattice
    np.testing.assert_array_equal(policy.view_gains(base.policy_view(privileged=True), 0), _brute_force_gains(env, policy))
    for _ in range(2):  # and again in the middle of an episode, from what has been seen since
        obs, *_ = env.step(policy.act(obs, base))
    np.testing.assert_array_equal(policy.view_gains(base.policy_view(privileged=True), 0), _brute_force_gains(env, policy))


def test_a_step_adds_the_predicted_gain_and_a_cached_view_set_is_the_same(env, tmp_path):
    base = env.unwrapped
    obs, _ = env.reset(seed=0, options={"start_pose": START_A})
    policy = OraclePolicy(cache_dir=str(tmp_path), seed=0)
    policy.reset(base)
    total = float(base.surface_coverage._surface_total[0])
    before = float(base.surface_coverage.coverage()[0]) * total
    obs, *_ = env.step(policy.act(obs, base))
    added = float(base.surface_coverage.coverage()[0]) * total - before
    assert policy.last_gain[0] > 0 and added == pytest.approx(policy.last_gain[0], abs=0.5)
    # A second policy reads the set from the disk cache: the same viewpoints and voxels.
    again = OraclePolicy(cache_dir=str(tmp_path), seed=0)
    again.reset(base)
    assert len(list((tmp_path / "views").glob("*.npz"))) == 1
    np.testing.assert_array_equal(again.views[0].cells, policy.views[0].cells)
    assert (again.views[0].visible != policy.views[0].visible).nnz == 0


def test_oracle_never_collides_or_leaves_the_navigable_space_and_maps_the_rooms(env, tmp_path):
    base = env.unwrapped
    obs, info = env.reset(seed=0, options={"start_pose": START_A})
    policy = OraclePolicy(cache_dir=str(tmp_path), seed=0)
    policy.reset(base)
    gt = base.scene_ground_truths()[0]
    for _ in range(20):
        obs, _, terminated, truncated, info = env.step(policy.act(obs, base))
        assert not bool(info["collision"][0]) and not bool(info["rejected_goal"][0])
        i, j = gt.world_to_cell(base.agent_xy.cpu().numpy())[0]
        assert gt.navigable[i, j], (i, j)
        if bool(terminated[0]) or bool(truncated[0]):
            break
    assert bool(info["success"][0]) and int(info["keyframes"][0]) <= 10  # 90 % of the 3D target, quickly


def test_view_lattice_keeps_clearance_and_coarsens_big_floors():
    navigable = np.zeros((60, 80), bool)
    navigable[5:55, 5:75] = True  # 5 x 7 m
    cells, spacing = view_lattice(navigable, 0.1, 0.5)
    assert spacing == pytest.approx(0.5) and len(cells) == 10 * 14
    assert navigable[cells[:, 0], cells[:, 1]].all()
    assert (cells.min(0) >= 6).all() and (cells.max(0) <= np.array([53, 73])).all()  # one cell off the edge
    few, wider = view_lattice(navigable, 0.1, 0.5, max_views=40)
    assert len(few) <= 40 and wider > 0.5


def test_view_set_round_trips_through_its_file(tmp_path):
    import scipy.sparse

    visible = scipy.sparse.csr_matrix(np.array([[1, 0, 1], [0, 0, 0], [1, 1, 0]], np.float32))
    views = ViewSet(cells=np.array([[1, 2], [3, 4], [5, 6]]), xy=np.zeros((3, 2), np.float32), visible=visible)
    views.save(tmp_path / "v.npz")
    back = ViewSet.load(tmp_path / "v.npz")
    np.testing.assert_array_equal(back.visible.toarray(), visible.toarray())
    np.testing.assert_array_equal(back.cells, views.cells)


def test_oracle_is_privileged_and_refuses_a_host_without_ground_truth(capsys):
    assert is_privileged("oracle") and is_privileged("oracle_lookahead") and not is_privileged("fbe")
    assert "oracle" in policy_names() and OraclePolicy.privileged
    host = FakeEnv(room_map(), (1.0, 1.0))  # a policy host with maps and a pose, and no ground truth (e.g. a real drone)

    def main(argv=None):
        load_policy("oracle", host)
        return 0

    assert run_cli(main, []) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --policy oracle is privileged"), err


def test_oracle_refuses_a_scene_without_an_observable_target(env):
    base = env.unwrapped
    env.reset(seed=0, options={"start_pose": START_A})
    policy = OraclePolicy(seed=0)
    try:
        base.surface_coverage.reset(torch.tensor([0]), [np.zeros((0, 3), np.int64)], np.zeros((1, 3)), np.ones((1, 3)))
        with pytest.raises(ValueError, match="0 target voxels"):
            policy.reset(base)
    finally:
        env.reset(seed=0, options={"reconfigure": True})  # the scene's own target again
