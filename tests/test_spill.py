"""The disk store: blocks written as they come, read back either way, nothing left behind."""

from __future__ import annotations

import errno
import gc
import os

import numpy as np
import pytest

from armtrack.errors import ArmtrackError
from armtrack.fusion import FusionSettings
from armtrack.fusion.smoother_stream import BlockSmoother, bytes_per_sample
from armtrack.pipeline.engine.spill import PREFIX, DiskStore
from faulty_disk import FaultyDisk


def _block(rng, n):
    return {"t": np.cumsum(rng.random(n)), "q": rng.normal(size=(n, 4)), "ok": rng.random(n) > 0.5,
            "P": rng.normal(size=(n, 21)).astype(np.float32), "sat": rng.random((n, 3)) > 0.9,
            "empty": np.zeros((0, 3))}


def test_blocks_come_back_as_written_forwards_and_backwards(tmp_path):
    rng = np.random.default_rng(0)
    written = [_block(rng, n) for n in (5, 1, 0, 300)]
    with DiskStore(tmp_path) as store:
        for b in written:
            store.append("a", b)
        store.append("b", {"x": np.arange(3)})
        assert store.count("a") == 4 and store.count("b") == 1 and store.count("none") == 0
        for got, want in zip(store.blocks("a"), written):
            assert got.keys() == want.keys()
            for k in want:
                assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
        back = list(store.blocks("a", ["P", "t"], reverse=True))
        assert [list(b) for b in back] == [["P", "t"]] * 4
        for got, want in zip(back, written[::-1]):
            assert np.array_equal(got["P"], want["P"]) and np.array_equal(got["t"], want["t"])
        folder = store.path
        assert os.path.dirname(folder) == str(tmp_path) and os.path.basename(folder).startswith(PREFIX)
        assert len(os.listdir(folder)) == 2
        store.drop("a")  # its file goes at once
        assert len(os.listdir(folder)) == 1 and list(store.blocks("a")) == []
        store.append("a", {"x": np.ones(2)})  # a new stream of that name
        assert [b["x"].tolist() for b in store.blocks("a")] == [[1.0, 1.0]]
    assert os.listdir(tmp_path) == []


def test_nothing_is_left_behind_on_an_error_ctrl_c_or_a_store_left_open(tmp_path):
    for error in (ValueError, KeyboardInterrupt):
        with pytest.raises(error):
            with DiskStore(tmp_path) as store:
                store.append("a", {"x": np.ones(1000)})
                raise error()
        assert os.listdir(tmp_path) == []
    store = DiskStore(tmp_path)
    store.append("a", {"x": np.ones(10)})
    assert os.listdir(tmp_path)
    del store
    gc.collect()
    assert os.listdir(tmp_path) == []


def _smooth_into(store, seconds=30.0):
    """A smoother of `seconds` s at 200 Hz with a field, its output read to the end."""
    rng = np.random.default_rng(1)
    n = int(seconds * 200)
    t = np.arange(n) / 200.0
    gyro = rng.normal(0, 0.3, (n, 3))
    acc = rng.normal(0, 0.2, (n, 3)) + [0, 0, 9.81]
    mag = rng.normal(0, 1e-6, (n, 3)) + [0, 2e-5, -4e-5]
    sm = BlockSmoother(FusionSettings(), has_mag=True, store=store, block_samples=1024)
    for a in range(0, n, 1500):
        sm.push(t[a:a + 1500], gyro[a:a + 1500], acc[a:a + 1500], mag[a:a + 1500])
    return sum(len(r) for _, r in sm.finish())


@pytest.mark.parametrize("expected", [None, 30 * 200 * bytes_per_sample(True)])
def test_a_full_disk_names_the_folder_and_the_bytes_needed_and_leaves_nothing(tmp_path, expected):
    with FaultyDisk(tmp_path, free=300_000):
        with pytest.raises(ArmtrackError) as e:
            with DiskStore(tmp_path, expected_bytes=expected) as store:
                _smooth_into(store)
    message = str(e.value)
    assert message.startswith(f"no space left on the device holding {tmp_path}, writing the smoother's spill files (")
    assert "free some space" in message and "\n" not in message
    if expected is None:
        assert "at least " in message and " MB more needed" in message
    else:  # what the whole spill needs beyond what was written
        assert f"{(expected - 300_000) / 1e6:,.1f} MB more needed, 0.3 MB written" in message
    assert e.value.errno == errno.ENOSPC
    assert os.listdir(tmp_path) == []


def test_a_quota_and_a_folder_that_cannot_be_written(tmp_path):
    with FaultyDisk(tmp_path, free=10_000, errno_=errno.EDQUOT):
        with pytest.raises(ArmtrackError, match=f"the disk quota is used up where {tmp_path}"):
            with DiskStore(tmp_path) as store:
                _smooth_into(store, 5.0)
    assert os.listdir(tmp_path) == []
    with FaultyDisk(tmp_path, mode="erofs"):
        with pytest.raises(ArmtrackError, match="read-only file system"):
            DiskStore(tmp_path)
    with pytest.raises(ArmtrackError, match="does not exist"):
        DiskStore(tmp_path / "missing")


def test_the_smoother_on_disk_keeps_what_it_says_and_frees_its_files_as_it_goes(tmp_path):
    with DiskStore(tmp_path) as store:
        assert _smooth_into(store, 10.0) == 2000
        assert os.listdir(store.path) == [] and store.held == 0
        assert store.peak == 2000 * bytes_per_sample(True)
