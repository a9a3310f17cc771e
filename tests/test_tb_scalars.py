"""The TensorBoard export reads real event files (written by torch's SummaryWriter, as SB3 writes them)."""

from __future__ import annotations

import csv
import io
import os
import time

import pytest
from torch.utils.tensorboard import SummaryWriter

from gleam_ms.rl.tb_scalars import main, read_scalars, scalars_csv


def _write(folder, values):
    writer = SummaryWriter(str(folder))
    for step, scalars in values.items():
        for tag, value in scalars.items():
            writer.add_scalar(tag, value, step)
    writer.close()


def test_resumed_runs_merge_by_step_and_filter_tags(tmp_path):
    _write(tmp_path / "tb" / "PPO_1", {128: {"train/approx_kl": 0.5, "time/fps": 3.0, "other/x": 1.0},
                                       256: {"train/approx_kl": 0.25}})
    time.sleep(0.05)
    later = tmp_path / "tb" / "PPO_2"
    _write(later, {256: {"train/approx_kl": 0.125, "train/entropy_loss": -8.3}, 384: {"time/fps": 4.0}})
    for f in later.iterdir():  # make the resumed run's file the newer one, whatever the clock's resolution
        os.utime(f, (time.time() + 5, time.time() + 5))

    table = read_scalars(tmp_path)
    assert table == {128: {"train/approx_kl": 0.5, "time/fps": 3.0},
                     256: {"train/approx_kl": 0.125, "train/entropy_loss": pytest.approx(-8.3)},
                     384: {"time/fps": 4.0}}
    rows = list(csv.reader(io.StringIO(scalars_csv(table))))
    assert rows[0] == ["step", "time/fps", "train/approx_kl", "train/entropy_loss"]
    assert rows[1] == ["128", "3", "0.5", ""] and rows[3] == ["384", "4", "", ""]

    out = tmp_path / "out" / "scalars.csv"
    assert main([str(tmp_path), str(out), "--tags", "train/"]) == 0
    assert out.read_text().splitlines()[0] == "step,train/approx_kl,train/entropy_loss"


def test_a_folder_without_events_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="no TensorBoard event files"):
        read_scalars(tmp_path)
