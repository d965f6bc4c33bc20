"""Fitness from Python (spec section 16): told with ask/tell for a task of one's own, built in
for air-hockey, recorded in data() and the metrics rows, read by the archive with
use_fitness, and refused when it is wrong."""

import numpy as np
import pytest

import aurora_qd


def point_robot(genotypes):
    """A point that walks 10 steps of (g0, g1)/10 from the origin, then of (g2, g3)/10; its
    fitness is minus the squared length of its steps (an energy), in [-4, 0]."""
    g = np.asarray(genotypes)
    steps = np.concatenate([np.repeat(g[:, None, :2], 10, 1), np.repeat(g[:, None, 2:], 10, 1)], 1)
    path = np.cumsum(steps / 10.0, axis=1)
    energy = (g ** 2).sum(1)
    return path, path[:, -1] / 2.0, -energy


def search(**kw):
    kw.setdefault("fitness_bounds", (-4.0, 0.0))
    return aurora_qd.Search(genotype_len=4, gene_bounds=(-1, 1), sensory_shape=(20, 2),
                            variant="handcoded", threads=1, **kw)


def drive(s, generations, fitness=lambda f: f):
    rows = []
    while s.generation < generations:
        path, truth, f = point_robot(s.ask())
        row = s.tell(path, ground_truth=truth, fitness=fitness(f))
        if row is not None:
            rows.append(row)
    return rows


def test_a_task_of_ones_own_records_its_fitness_and_the_qd_metrics():
    s = search()
    rows = drive(s, 5)
    data = s.data()
    _, _, f = point_robot(data["genes"])
    assert np.array_equal(data["fitness"], f)
    row = rows[-1]
    assert row["max_fitness"] == f.max()
    assert row["qd_score"] == pytest.approx((f + 4.0).sum(), rel=1e-12)
    assert row["mean_fitness"] == pytest.approx(f.mean(), rel=1e-12)
    assert 0 < row["grid_coverage"] <= 1 and 0 <= row["entropy"] <= 1
    frame = s.data(return_type="pandas")
    assert list(frame.columns)[-1] == "fitness"
    assert s.archive_csv().splitlines()[0].endswith(",curiosity,fitness")


def test_use_fitness_is_read_and_a_constant_fitness_changes_nothing():
    plain = search(fitness_bounds=None)
    while plain.generation < 8:
        path, truth, _ = point_robot(plain.ask())
        plain.tell(path, ground_truth=truth)
    constant = search(use_fitness=True)
    drive(constant, 8, fitness=lambda f: np.full_like(f, -1.5))
    keys = ["genes", "descriptor", "curiosity"]
    assert all(np.array_equal(plain.data()[k], constant.data()[k]) for k in keys)
    fit = search(use_fitness=True)
    drive(fit, 8)
    assert not np.array_equal(plain.data()["genes"], fit.data()["genes"])


def test_save_and_load_keep_the_fitness(tmp_path):
    a = search(use_fitness=True)
    drive(a, 4)
    a.save(tmp_path / "s.ckpt")
    b = aurora_qd.Search.load(tmp_path / "s.ckpt")
    assert np.array_equal(a.data()["fitness"], b.data()["fitness"])
    assert drive(a, 8) == drive(b, 8)


def test_air_hockey_has_its_fitness_built_in(tmp_path):
    s = aurora_qd.Search(task="air-hockey", variant="handcoded", offspring=16, threads=1)
    while s.generation < 2:
        row = s.step()
    assert row["max_fitness"] <= 0 and "grid_mean_fitness" in row
    assert (s.data()["fitness"] <= 0).all()
    with pytest.raises(ValueError, match="fitness_bounds is for a task of your own"):
        aurora_qd.Search(task="air-hockey", variant="handcoded", fitness_bounds=(-1, 0))


def test_wrong_fitness_is_refused_with_its_row():
    s = search()
    drive(s, 1)
    path, truth, f = point_robot(s.ask())
    cases = [
        (None, "evaluation 0: it has no fitness"),
        (np.where(np.arange(len(f)) == 3, np.nan, f), "evaluation 3: its fitness is not finite"),
        (np.where(np.arange(len(f)) == 2, 1.0, f), "evaluation 2: its fitness 1 lies outside"),
        (f[:-1], r"fitness must have shape"),
    ]
    for fitness, says in cases:
        with pytest.raises(ValueError, match=says):
            s.tell(path, ground_truth=truth, fitness=fitness)
    # A refused tell leaves the batch asked: the right one goes through.
    assert s.tell(path, ground_truth=truth, fitness=f) is not None
    plain = search(fitness_bounds=None)
    path, truth, f = point_robot(plain.ask())
    with pytest.raises(ValueError, match="declares no fitness bounds"):
        plain.tell(path, ground_truth=truth, fitness=f)
    with pytest.raises(ValueError, match="use_fitness needs a task with a fitness"):
        search(fitness_bounds=None, use_fitness=True)
    for bounds in [(0.0, 0.0), (1.0, -1.0), (float("nan"), 0.0), (-float("inf"), 0.0)]:
        with pytest.raises(ValueError, match="fitness bounds must be finite"):
            search(fitness_bounds=bounds)


def test_the_maze_is_a_built_in_task_with_its_fitness():
    """`task="maze"` steps in Rust; its fitness, minus the summed squared wheel outputs of
    2000 steps (each output in [-1, 1]), lies in its declared [-4000, 0]."""
    s = aurora_qd.Search(task="maze", variant="handcoded", offspring=10,
                         initial_population=10, threads=1)
    rows = [s.step() for _ in range(3)]
    row = rows[-1]
    assert row["generation"] == 1 and row["size"] == len(s)
    data = s.data()
    assert np.all((-4000.0 <= data["fitness"]) & (data["fitness"] <= 0.0))
    assert row["max_fitness"] == data["fitness"].max()
    # Its ground truth is the robot's final position, inside the world, [0, 600]².
    gt = data["ground_truth"]
    assert np.all((0 <= gt) & (gt <= 600)) and 0 < row["grid_coverage"] <= 1
