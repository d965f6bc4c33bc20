"""A task of one's own from Python (issue 23): its defaults adapt to its data (l from the
initial population's descriptors, the retraining schedule scaled to the generations), every
training reports how it went, the metrics history is kept, and `out=` writes a run directory
that reads back as `aurora run`'s."""

import numpy as np
import pandas as pd
import pytest

import aurora_qd

GENERATIONS = 30


def point_robot(genotypes):
    """A point steered by 5 (vx, vy) pairs held for 4 steps each, 20 steps from the origin;
    its ground truth is where it ends, scaled into [-1, 1]."""
    g = np.asarray(genotypes)
    steps = np.repeat(g.reshape(len(g), 5, 2), 4, axis=1) / 20.0
    path = np.cumsum(steps, axis=1)
    return path, path[:, -1]


def own(**kw):
    return aurora_qd.Search(genotype_len=10, gene_bounds=(-1, 1), sensory_shape=(20, 2),
                            variant="incremental", encoder="mlp", generations=GENERATIONS,
                            threads=1, **kw)


def drive(s):
    while s.generation < GENERATIONS:
        path, truth = point_robot(s.ask())
        s.tell(path, ground_truth=truth)


def test_the_schedule_fits_the_budget_and_every_training_reports(tmp_path):
    s = own()
    drive(s)
    trainings = s.trainings()
    # The thesis preset's retraining generations (the spec's schedule) scaled to 30: round(g * 30 / 5000), dropping 0, the last generation
    # and repeats; the initial training is generation 0.
    thesis = [50, 150, 350, 750, 1550, 3150]
    scaled = []
    for g in thesis:
        r = int(np.floor(g * GENERATIONS / 5000 + 0.5))
        if 1 <= r < GENERATIONS and (not scaled or scaled[-1] < r):
            scaled.append(r)
    assert scaled == [1, 2, 5, 9, 19]
    generations = [t["generation"] for t in trainings]
    assert generations == [0] + scaled
    for t in trainings:
        assert t["epochs"] >= 1
        assert np.isfinite(t["loss_first"]) and np.isfinite(t["loss_last"])
        assert t["relative_rmse"] > 0 and t["code_spread"] >= 0
        assert t["lines"][0].startswith(f"generation {t['generation']}: trained for")
        assert "loss " in t["lines"][0] and "of the data's spread" in t["lines"][0]
    retrained = [t for t in trainings if t["generation"] > 0]
    for t in retrained:
        assert 0 <= t["dropped"] <= t["size_before"]
        assert t["threshold_before"] > 0 and t["threshold_after"] > 0


def test_the_archive_grows_from_its_first_generation():
    s = own()
    drive(s)
    m = s.metrics()
    assert list(m["generation"]) == list(range(GENERATIONS))
    # The initial population's 200 are in at generation 0; l comes from their codes (VAT),
    # so offspring join before the first retraining.
    assert m["size"][0] < m["size"][1] or m["size"][1] > 200 // 2
    assert m["size"].iloc[-1] > m["size"][0]
    assert m["threshold"][0] != 0.01
    rows = s.metrics(return_type="dict")
    assert np.array_equal(rows["size"], m["size"].to_numpy(dtype=np.float64))


def test_out_writes_a_run_directory_that_reads_as_a_run(tmp_path):
    out = tmp_path / "own"
    s = own(out=out)
    drive(s)
    history = s.metrics()
    run = s.finish()
    for name in ["config.toml", "metrics.csv", "archive.csv", "sensory.csv", "log.txt"]:
        assert (out / name).is_file(), name
    pd.testing.assert_frame_equal(run.metrics, history)
    assert len(run.archive) == s.metrics()["size"].iloc[-1]
    log = (out / "log.txt").read_text()
    for t in s.trainings():
        for line in t["lines"]:
            assert line in log
    with pytest.raises(ValueError, match="no run directory"):
        s.finish()


def test_out_refuses_an_existing_run_without_force(tmp_path):
    out = tmp_path / "own"
    s = own(out=out)
    drive(s)
    s.finish()
    before = (out / "archive.csv").read_bytes()
    with pytest.raises((ValueError, FileExistsError)):
        own(out=out)
    assert (out / "archive.csv").read_bytes() == before


def test_the_readme_snippet_runs_as_written(tmp_path, monkeypatch):
    """The README's first Python snippet, executed as it stands on 3 generations, and its
    simulator is the one readme_snippet.py measures."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    readme = (root / "README.md").read_text()
    section = readme[readme.index("## Python"):]
    code = section[section.index("```python\n") + 10:]
    code = code[:code.index("```")]
    assert code.count("100") == 2, "the snippet's budget appears twice"
    # docs/python.md opens with the same snippet.
    assert "```python\n" + code in (root / "docs" / "python.md").read_text()
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(code.replace("100", "3"), "README.md", "exec"), scope)
    assert scope["search"].generation == 3
    assert list(scope["history"]["generation"]) == [0, 1, 2]
    import importlib.util

    example = Path(__file__).resolve().parents[1] / "examples" / "readme_snippet.py"
    spec = importlib.util.spec_from_file_location("readme_snippet", example)
    snippet = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(snippet)
    genes = np.linspace(-1, 1, 10)
    np.testing.assert_array_equal(scope["simulate"](genes), snippet.simulate(genes))
    # By hand: the first 5 steps go by (g0, g1)/25 each, the last ends at the sum of all 5
    # velocities times 5 steps, over 25.
    path = snippet.simulate(genes)
    np.testing.assert_allclose(path[0], genes[:2] / 25)
    np.testing.assert_allclose(path[-1], genes.reshape(5, 2).sum(0) * 5 / 25)
