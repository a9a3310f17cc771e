"""scripts/device_check.py: its checks can fail, and its CPU stages pass on this machine."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from transforms3d.euler import euler2mat, euler2quat

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "device_check.py"


def load_script():
    spec = importlib.util.spec_from_file_location("device_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_depth_comparison_accepts_edge_noise_and_rejects_a_shift():
    dc = load_script()
    with np.load(dc.REFERENCE) as ref:
        depth = ref["depth"]
    assert depth.dtype == np.int16 and depth.shape == (2, 4, dc.CAMERA_SIZE, dc.CAMERA_SIZE)
    noisy = depth.copy()
    noisy[0, 0, 0, :20] += 50  # 20 pixels: far below the allowed fraction
    assert dc.compare_depth(noisy, depth)[0]
    shifted = np.roll(depth, 3, axis=-1)  # a camera turned by ~4 degrees
    ok, text = dc.compare_depth(shifted, depth)
    assert not ok and "differ by > 10 mm" in text
    assert not dc.compare_depth(depth[:1], depth)[0]


def test_camera_pose_errors_against_an_independent_camera_model():
    dc = load_script()
    yaw = np.array([0.3, -2.0])
    p = np.array([[1.0, 2.0, 1.5], [-3.0, 0.5, 1.5]])
    q = np.stack([euler2quat(0, 0, y) for y in yaw])
    gl_from_sapien = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)  # columns: GL x, y, z in the SAPIEN camera frame
    cams = np.zeros((4, 2, 4, 4))
    for k in range(4):
        for b in range(2):
            cams[k, b, :3, :3] = euler2mat(0, 0, yaw[b] + k * math.pi / 2) @ gl_from_sapien
            cams[k, b, :3, 3] = p[b]
            cams[k, b, 3, 3] = 1
    pos, heading = dc.camera_pose_errors(cams, p, q)
    assert pos < 1e-9 and heading < 1e-9
    turned = cams.copy()
    turned[2, 1, :3, :3] = euler2mat(0, 0, 0.1) @ turned[2, 1, :3, :3]
    assert dc.camera_pose_errors(turned, p, q)[1] == pytest.approx(0.1)


@pytest.mark.render
def test_cpu_stages_pass_here():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--cpu-stages"], capture_output=True, text=True, timeout=900,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "stage 3 (CPU side: the reference re-rendered on CPU): OK" in proc.stdout
    assert "0.00% of 32768 pixels" in proc.stdout, proc.stdout
