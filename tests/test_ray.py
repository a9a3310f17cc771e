"""Ray: evaluation workers give the rows of an in-process run (also on resume and with a broken scene), the
ground-truth cache filled in parallel, a local Ray instance that stays on loopback, the message when Ray is missing.

One local Ray instance serves the whole module (starting one takes seconds), started the way the evaluator
starts it. Real procedural scenes, small cameras, short episodes with sensor noise (so the per-episode seeding of
torch's generator is exercised too).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gleam_ms.evaluate import EvalSettings, evaluate, read_curves, read_episodes
from gleam_ms.ray_cluster import INSTALL_HINT, is_loopback, ray_installed

needs_ray = pytest.mark.skipif(not ray_installed(), reason="ray is not installed (pip install 'gleam-ms[ray]')")

SCENES = "procthor-4-room:test:2"


def settings_for(out, **kw) -> EvalSettings:
    defaults = dict(policy="random", scenes=SCENES, episodes_per_scene=1, budget=3, seed=3, out=str(out),
                    progress=False,
                    config={"camera_width": 64, "camera_height": 64, "pose_noise_std_m": 0.05,
                            "depth_noise_std_m": 0.02})
    defaults.update(kw)
    return EvalSettings(**defaults)


def rows_by_episode(folder) -> dict:
    """Rows keyed by (scene, episode), without the wall time (the only column that may differ)."""
    rows = read_episodes(folder / "episodes.csv")
    return {(r["scene"], r["episode"]): {k: v for k, v in r.items() if k != "wall_time_s"} for r in rows}


def curves_of(folder) -> dict:
    return {k: v.tolist() for k, v in read_curves(folder / "curves.csv").items()}


@pytest.fixture(scope="module")
def ray_local():
    if not ray_installed():
        pytest.skip("ray is not installed (pip install 'gleam-ms[ray]')")
    from gleam_ms.ray_cluster import connect

    ray, started = connect(None, num_cpus=2)
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    """Two scenes x two episodes evaluated in this process, no Ray involved (today's path)."""
    out = tmp_path_factory.mktemp("in_process")
    evaluate(settings_for(out, episodes_per_scene=2))
    return out


@needs_ray
def test_local_ray_listens_and_connects_on_loopback_only(ray_local):
    import psutil

    @ray_local.remote(num_cpus=1)
    class Probe:
        def pid(self) -> int:
            import os

            return os.getpid()

    probes = [Probe.remote() for _ in range(2)]
    worker_pids = set(ray_local.get([p.pid.remote() for p in probes]))
    me = psutil.Process()
    processes = [me] + me.children(recursive=True)  # GCS, raylet, agents and workers all descend from the driver
    assert worker_pids <= {p.pid for p in processes}
    listening, outside = [], []
    for proc in processes:
        try:
            sockets = proc.net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        for s in sockets:
            if s.status == psutil.CONN_LISTEN:
                listening.append(s.laddr)
            for address in (s.laddr, s.raddr):
                if address and not is_loopback(address.ip):
                    outside.append((proc.name(), s.status, s.laddr, s.raddr))
    for p in probes:
        ray_local.kill(p)
    assert listening, "found no listening socket of Ray's processes: the check would see nothing"
    assert not outside, f"Ray sockets off loopback: {outside[:5]}"


@pytest.mark.render
@needs_ray
def test_two_workers_give_the_rows_of_one_process_and_resume(ray_local, in_process, tmp_path):
    # Fresh folder, one episode per scene: each worker takes one scene, so the second scene runs in a process
    # that never saw the first (the in-process run built the first scene before it).
    evaluate(settings_for(tmp_path, workers=2))
    expected, got = rows_by_episode(in_process), rows_by_episode(tmp_path)
    assert set(got) == {(s, 0) for s, _ in expected}
    assert got == {k: v for k, v in expected.items() if k[1] == 0}
    assert all(r["coverage"] > 0 for r in got.values())
    # Resume with a second episode per scene: only the missing episodes run, the first rows stay as written.
    before = (tmp_path / "episodes.csv").read_text().splitlines()
    summary = evaluate(settings_for(tmp_path, workers=2, episodes_per_scene=2, resume=True))
    after = (tmp_path / "episodes.csv").read_text().splitlines()
    assert after[: len(before)] == before and len(after) == len(before) + 2
    assert rows_by_episode(tmp_path) == expected
    assert curves_of(tmp_path) == curves_of(in_process)
    assert summary["complete"] is True and summary["num_episodes"] == 4
    # The same poses; workers may finish scenes in another order, so compare the content, not the key order.
    on_disk = json.loads((tmp_path / "starts.json").read_text())
    assert on_disk == json.loads((in_process / "starts.json").read_text())


@pytest.mark.render
@needs_ray
def test_a_scene_that_fails_to_load_is_reported_and_skipped_by_the_workers(ray_local, in_process, tmp_path):
    scene = next(iter(rows_by_episode(in_process)))[0]
    broken = tmp_path / "broken.obj"
    broken.write_text("this is not a mesh\n")
    evaluate(settings_for(tmp_path / "out", scenes=f"{scene},{broken}", workers=2))
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert list(summary["failed_scenes"]) == [f"{tmp_path.name}-broken"]
    assert list(rows_by_episode(tmp_path / "out")) == [(scene, 0)]
    assert rows_by_episode(tmp_path / "out")[(scene, 0)] == {**rows_by_episode(in_process)[(scene, 0)],
                                                            "scene_index": 0}


def test_without_ray_more_workers_say_how_to_install_it(tmp_path):
    # A fresh interpreter in which ray cannot be imported, whether or not it is installed here.
    code = ("import sys\n"
            "sys.modules['ray'] = None\n"  # what a missing package looks like to import and find_spec
            "from gleam_ms.evaluate import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    run = subprocess.run([sys.executable, "-c", code, "--policy", "random", "--scenes", SCENES, "--workers", "2",
                          "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [INSTALL_HINT]
    assert "pip install 'gleam-ms[ray]'" in INSTALL_HINT
    assert not (tmp_path / "out").exists()  # nothing was started or written


def test_loopback_addresses():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("::ffff:127.0.0.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("::") and not is_loopback("192.0.2.2")
    assert not is_loopback("::ffff:192.0.2.2")



@needs_ray
def test_cache_command_fills_the_cache_with_the_envs_ground_truth_in_parallel(ray_local, tmp_path, capsys, caplog):
    import numpy as np

    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.scene_builders.cache import env_ground_truth_config, main
    from gleam_ms.scene_builders.catalog import _GT_ARRAYS, _load_gt, resolve_scenes
    from gleam_ms.scene_builders.ground_truth import compute_ground_truth

    with caplog.at_level("INFO", logger="gleam_ms.scene_builders.cache"):  # one progress line per scene
        assert main([SCENES, "--workers", "2", "--cache-dir", str(tmp_path)]) == 0
    assert sum(": computed in " in message for message in caplog.messages) == 2
    assert "2 computed, 0 already cached" in capsys.readouterr().out.splitlines()[-1]  # the summary, on stdout
    files = sorted((tmp_path / "gt").iterdir())
    assert [f.suffix for f in files] == [".npz", ".npz"]  # no temporary files left behind
    source = resolve_scenes(SCENES)[0]
    cfg = env_ground_truth_config(ExploreConfig())
    path = source.gt_cache_path(source.geometry(), cfg, tmp_path)
    assert path in files
    cached, direct = _load_gt(path), compute_ground_truth(source.geometry(), cfg)
    for key in _GT_ARRAYS:
        np.testing.assert_array_equal(getattr(cached, key), getattr(direct, key), err_msg=key)
    assert main([SCENES, "--workers", "2", "--cache-dir", str(tmp_path)]) == 0
    assert "0 computed, 2 already cached" in capsys.readouterr().out.splitlines()[-1]
