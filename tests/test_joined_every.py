"""The engine's joins at a figure's samples (Joined(every=k)), its sampled-alike and unwrap shortcuts,
and the report's figures drawn in a forked process: each the same, to the bit, as the long way."""

from __future__ import annotations

import os

import numpy as np
import pytest

from armtrack.formats.mcap.topic_data import TopicData
from armtrack.pipeline.engine.joined import Follow, Joined, _unwrap
from armtrack.pipeline.report import drawing
from armtrack.pipeline.report.drawing import FigureJob, draw_figures  # noqa: F401 (the forked script imports it from here)

rng = np.random.default_rng(24)


def _piece(topic: str, t: np.ndarray, **cols) -> TopicData:
    t = np.asarray(t, np.int64)
    return TopicData(topic, "x", t, {"t": t, **cols}, {})


def _topics(n: int = 3001):
    """A clock at 200 Hz; a quaternion topic on the same stamps; a point topic at 100 Hz, offset;
    joint angles at 150 Hz that wrap (unwrapped before they are interpolated)."""
    clock = np.arange(n, dtype=np.int64) * 5_000_000 + 1_000_000_000
    q = rng.normal(size=(n, 4))
    slow = np.arange(n // 2 + 2, dtype=np.int64) * 10_000_000 + 999_000_000
    mid = np.arange(int(n / 1.33) + 2, dtype=np.int64) * 6_666_667 + 998_000_000
    angles = (np.cumsum(rng.normal(0, 0.4, (len(mid), 3)), axis=0) + np.pi) % (2 * np.pi) - np.pi
    return {"/c": (clock, {"epsilon": rng.normal(size=n)}), "/q": (clock, {"quaternion": q}),
            "/p": (slow, {"point": rng.normal(size=(len(slow), 3))}), "/j": (mid, {"position": angles})}


def _blocks(joined: Joined, topics: dict, cuts: int) -> list:
    """The joined blocks of the topics given in ``cuts`` steps, each topic known up to its step's end."""
    out = []
    edges = np.linspace(min(t[0] for t, _ in topics.values()), max(t[-1] for t, _ in topics.values()) + 1, cuts + 1)
    for lo, hi in zip(edges[:-1], edges[1:]):
        pieces, known = {}, {}
        for name, (t, cols) in topics.items():
            sel = (t >= lo) & (t < hi)
            pieces[name] = _piece(name, t[sel], **{k: v[sel] for k, v in cols.items()})
            known[name] = int(hi) - 1
        b = joined.push(pieces, known)
        if b is not None:
            out.append(b)
    b = joined.finish()
    return out + ([b] if b is not None else [])


def _joined(every: int = 1) -> Joined:
    return Joined("/c", ("epsilon",), {"q": Follow("/q", "quaternion", "quaternion"),
                                       "s": Follow("/q", "quaternion", "slerp"),
                                       "p": Follow("/p", "point"),
                                       "j": Follow("/j", "position", unwrap=True)}, every=every)


@pytest.mark.parametrize("every, cuts", [(7, 13), (120, 5), (1, 9)])
def test_every_gives_the_full_joins_samples_at_its_places(every, cuts):
    topics = _topics()
    full, drawn = _blocks(_joined(), topics, cuts), _blocks(_joined(every), topics, cuts)
    index = np.concatenate([b.index for b in full])
    keep = index % every == 0
    assert np.array_equal(np.concatenate([b.index for b in drawn]), index[keep])
    assert np.array_equal(np.concatenate([b.t for b in drawn]), np.concatenate([b.t for b in full])[keep])
    for key in ("q", "s", "p", "j"):
        a = np.concatenate([b.values[key] for b in full])[keep]
        assert np.array_equal(np.concatenate([b.values[key] for b in drawn]), a, equal_nan=True), key
        assert np.isfinite(a).all() if key != "s" else np.isfinite(a[1:-1]).all()
    assert np.array_equal(np.concatenate([b.clock["epsilon"] for b in drawn]),
                          np.concatenate([b.clock["epsilon"] for b in full])[keep])


def test_sampled_alike_values_are_copies():
    topics = _topics(400)
    blocks = _blocks(Joined("/c", (), {"p": Follow("/c", "epsilon")}), topics, 4)
    assert np.array_equal(np.concatenate([b.values["p"] for b in blocks]), topics["/c"][1]["epsilon"])
    blocks[0].values["p"][:] = 0.0  # a consumer that writes into its values spoils no one else's
    assert not np.array_equal(topics["/c"][1]["epsilon"][: len(blocks[0])], 0.0)


@pytest.mark.parametrize("x", [
    np.cumsum(rng.normal(0, 0.3, (5000, 4)), axis=0),  # no step of pi: the shortcut
    (np.cumsum(rng.normal(0, 0.3, (5000, 4)), axis=0) + np.pi) % (2 * np.pi) - np.pi,  # wraps
    np.array([[-0.0, 1.0], [-0.0, 1.5], [0.5, np.nan], [0.7, 2.0]]),  # negative zeros, a NaN
    np.array([[-0.0, 1.0], [-0.0, 1.5], [-0.0, 2.0]]),  # negative zeros np.unwrap makes positive but the first
    np.array([[-0.0, 3.0]]), np.zeros((0, 2)),
])
def test_unwrap_is_numpys_to_the_bit(x):
    assert _unwrap(x).tobytes() == np.unwrap(x, axis=0).tobytes()


def _png(seed: int) -> bytes:
    """A small figure's PNG (a figure job)."""
    from armtrack.pipeline.report.figures import _time_figure

    r = np.random.default_rng(seed)
    return _time_figure(np.arange(300) / 10, [("x", r.normal(size=300), None)], "g", "y", f"figure {seed}")


def _pid(_seed: int) -> bytes:
    return str(os.getpid()).encode()


# run in a fresh interpreter: a test process has other tests' threads, where no fork is taken
FORKED = """
import os, sys
sys.path.insert(0, sys.argv[1])
from test_joined_every import FigureJob, _pid, _png, drawing, draw_figures
assert drawing._may_fork(), "no fork here"
jobs = [FigureJob(f"f{i}", _png, (i,), cost=c) for i, c in enumerate((1, 4, 1, 2, 1))]
forked = draw_figures(jobs)
pids = draw_figures([FigureJob(f"p{i}", _pid, (i,)) for i in range(4)])
drawing._may_fork = lambda: False
here = draw_figures(jobs)
print(list(forked) == [j.name for j in jobs], forked == here, len({p.decode() for p in pids.values()} - {str(os.getpid())}))
"""


def test_figures_drawn_in_a_fork_are_those_drawn_here():
    import subprocess
    import sys

    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one processor: no fork is taken")
    # from the tests' folder: in the project's root, "-c" would import the source tree's armtrack
    # (its formats and pipeline live beside it) rather than the installed package
    here = os.path.dirname(os.path.abspath(__file__))
    r = subprocess.run([sys.executable, "-c", FORKED, here], capture_output=True, text=True, cwd=here)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True", "1"]  # in order, the same bytes, one other process drew


def test_the_work_is_shared_by_cost():
    jobs = [FigureJob(f"f{i}", _png, (i,), cost=c) for i, c in enumerate((1, 4, 1, 2, 2, 1, 1, 1, 1))]
    theirs = drawing._share(jobs)
    there = sum(j.cost for j in theirs)
    assert there == sum(j.cost for j in jobs) - there == 7


def test_joint_sums_without_the_offset_give_the_same_errors():
    from armtrack.error_sums import JointSums
    from armtrack.metrics import joint_angle_errors

    est, true = rng.normal(0, 2, (2, 500, 3))
    mask = rng.random((500, 3)) > 0.1
    with_offset, without = JointSums(3), JointSums(3, offset=False)
    for sums in (with_offset, without):
        for part in np.array_split(np.arange(500), 4):
            sums.add(est[part], true[part], mask[part])
        sums.settle()
    for j in range(3):
        a, b = with_offset.result(j), without.result(j)
        whole = joint_angle_errors(est[mask[:, j], j], true[mask[:, j], j])
        assert (a.rmse_deg, a.peak_deg, a.samples) == (b.rmse_deg, b.peak_deg, b.samples)
        assert abs(a.rmse_deg - whole.rmse_deg) < 1e-9 and abs(a.offset_deg - whole.offset_deg) < 1e-9
        assert np.isnan(b.offset_deg) and np.isnan(b.offset_free_rmse_deg)
