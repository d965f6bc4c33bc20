"""aurora_qd against the `aurora` binary's own results: whole runs, ask/tell with a pure-Python
ballistic task, save/load, run directories as DataFrames, encoders, tasks of one's own and
bad input."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import aurora_qd

BALLISTIC = Path(__file__).resolve().parents[1] / "examples" / "ballistic.py"
_spec = importlib.util.spec_from_file_location("ballistic", BALLISTIC)
_ballistic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ballistic)
evaluate = _ballistic.evaluate


def drive(search, generations, offset, scale):
    rows = []
    while search.generation < generations:
        sensory, truth, alive = evaluate(search.ask(), offset, scale)
        row = search.tell(sensory, ground_truth=truth, alive=alive)
        if row is not None:
            rows.append(row)
    return rows


CASES = [
    dict(variant="handcoded", preset="thesis", generations=30),
    dict(variant="genotype", preset="cully2019", generations=20),
    dict(variant="incremental", encoder="ae", preset="thesis", generations=25,
         training__epochs=10, retrain_after=[10, 20]),
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: c["variant"])
def test_ask_tell_with_a_python_ballistic_task_reproduces_aurora_run(tmp_path, case):
    run = aurora_qd.run(tmp_path / "run", figures=False, **case)
    assert run.complete
    offset, scale = (0.1, 0.8) if case["preset"] == "cully2019" else (0.0, 1.0)
    # With the run's own reference distribution, the metrics are tracked too.
    reference = run.reference.to_numpy()
    search = aurora_qd.Search(task="ballistic", threads=1, reference=reference, **case)
    rows = drive(search, case["generations"], offset, scale)
    assert search.archive_csv() == (tmp_path / "run" / "archive.csv").read_text()
    # The metrics rows are the run's, to the bit.
    metrics = run.metrics
    for column in ["size", "added", "replaced", "rejected", "threshold", "klc_mean", "coverage",
                   "min_curiosity"]:
        assert [r[column] for r in rows] == list(metrics[column]), column
    assert len(search) == len(run.archive)


def test_save_and_load_in_the_middle_of_a_run_change_nothing(tmp_path):
    case = dict(CASES[2])
    generations = case.pop("generations")
    # With a reference, so that the metrics must survive the save too.
    grid = np.linspace(-1, 1, 9)
    reference = np.array([[x, y] for x in grid for y in grid])
    a = aurora_qd.Search(task="ballistic", threads=1, reference=reference, **case)
    drive(a, 12, 0.0, 1.0)
    a.save(tmp_path / "search.ckpt")
    b = aurora_qd.Search.load(tmp_path / "search.ckpt", threads=2)
    assert (b.generation, len(b), b.threshold) == (a.generation, len(a), a.threshold)
    rows = drive(a, generations, 0.0, 1.0)
    assert "klc_mean" in rows[0]
    assert rows == drive(b, generations, 0.0, 1.0)
    assert a.archive_csv() == b.archive_csv()
    data = b.data()
    assert data["genes"].shape == (len(b), 2) and data["descriptor"].shape == (len(b), 2)
    frame = b.data(return_type="pandas")
    assert list(frame.columns) == ["g0", "g1", "gt0", "gt1", "bd0", "bd1", "curiosity"]


def test_a_run_directory_opens_as_frames_and_its_model_encodes_its_archive(tmp_path):
    run = aurora_qd.run(tmp_path / "r", variant="incremental", generations=12,
                        training__epochs=5, retrain_after=[6], figures=False)
    assert run.config["variant"] == "incremental" and run.config["training"]["epochs"] == 5
    assert list(run.metrics.columns[:3]) == ["generation", "size", "threshold"]
    assert len(run.metrics) == 12
    assert list(run.reference.columns) == ["gt0", "gt1"]
    assert sorted(run.trainings) == [0, 6] and "train_loss" in run.trainings[6].columns
    encoder = run.model()
    archive = run.archive
    genes = archive[["g0", "g1"]].to_numpy()
    sensory, _, alive = evaluate(genes, 0.0, 1.0)
    assert alive.all()
    codes = encoder.encode(sensory)
    np.testing.assert_array_equal(codes, archive[["bd0", "bd1"]].to_numpy())
    back = encoder.reconstruct(sensory)
    assert back.shape == sensory.shape and np.isfinite(back).all()
    with pytest.raises(FileNotFoundError):
        run.model(3)
    # Resuming a complete run leaves it as it is.
    again = aurora_qd.resume(tmp_path / "r", figures=False)
    assert again.archive.equals(archive)


def arm(genotypes):
    """A planar two-link arm's fingertip (x, y, angle) over 10 steps."""
    t = np.linspace(0.0, 1.0, 10)[None, :]
    g = np.asarray(genotypes)
    shoulder = g[:, :1] + t * (g[:, 2:3] - g[:, :1])
    elbow = g[:, 1:2] + t * (g[:, 3:4] - g[:, 1:2])
    x = np.cos(shoulder) + np.cos(shoulder + elbow)
    y = np.sin(shoulder) + np.sin(shoulder + elbow)
    return np.stack([x, y, shoulder + elbow], axis=2), np.stack([x[:, -1], y[:, -1]], axis=1)


def test_a_task_of_ones_own_with_a_recurrent_encoder(tmp_path):
    search = aurora_qd.Search(genotype_len=4, gene_bounds=(-math.pi, math.pi),
                              sensory_shape=(10, 3), ground_truth_bounds=((-2, 2), (-2, 2)),
                              variant="incremental", encoder="lstm", network__hidden=8,
                              training__epochs=3, retrain_after=[3], offspring=50, threads=1)
    rows = []
    while search.generation < 6:
        genotypes = search.ask()
        assert genotypes.shape[1] == 4 and (np.abs(genotypes) <= math.pi).all()
        sensory, truth = arm(genotypes)
        row = search.tell(sensory, ground_truth=truth)
        if row is not None:
            rows.append(row)
    assert [r["generation"] for r in rows] == list(range(6))
    assert rows[3]["dropped"] is not None and rows[2]["dropped"] is None
    assert "klc_mean" not in rows[0]  # no reference, no metrics
    codes = search.encode(arm(search.ask())[0])
    assert codes.shape[1] == 2 and np.isfinite(codes).all()
    with pytest.raises(ValueError, match="built-in task"):
        aurora_qd.Search(genotype_len=4, gene_bounds=(0, 1), sensory_shape=(10, 3),
                         variant="genotype").step()


def test_bad_input_raises_python_exceptions_with_one_line_messages(tmp_path):
    with pytest.raises(ValueError, match="more than this machine can use"):
        aurora_qd.Search(task="ballistic", variant="handcoded", threads=100_000)
    s = aurora_qd.Search(task="ballistic", variant="handcoded", threads=1)
    with pytest.raises(ValueError, match="without an ask"):
        s.tell(np.zeros((1, 50, 2)))
    genotypes = s.ask()
    n = len(genotypes)
    with pytest.raises(ValueError, match=rf"\({n}, 50, 2\)"):
        s.ask()
    with pytest.raises(ValueError, match=rf"\({n}, 50, 2\)"):
        s.tell(np.zeros((n - 1, 50, 2)))
    with pytest.raises(ValueError, match=rf"\({n}, 50, 2\)"):
        s.tell(np.zeros((n, 50, 3)))
    sensory, truth, alive = evaluate(genotypes, 0.0, 1.0)
    first = int(np.flatnonzero(alive)[0])
    sensory[first, 7, 1] = np.nan
    with pytest.raises(ValueError, match=rf"evaluation {first}\b.*not finite"):
        s.tell(sensory, ground_truth=truth, alive=alive)
    for bad in [dict(no_such=1), dict(ballistic__gene_mn=0.05), dict(generations=0),
                dict(variant="nope")]:
        with pytest.raises(ValueError) as e:
            aurora_qd.run(tmp_path / "bad", **bad)
        assert "\n" not in str(e.value)
    # The handcoded variant reads the ground truth: it must be told.
    with pytest.raises(ValueError, match=rf"ground_truth of shape \({n}, 2\)"):
        s.tell(np.zeros((n, 50, 2)))
    for bad in [dict(gene_bounds=(1.0, 0.0)), dict(gene_bounds=(0.0, float("nan"))),
                dict(sensory_shape=(0, 2)), dict(ground_truth_bounds=((0, 0), (0, 1)))]:
        kw = dict(genotype_len=2, gene_bounds=(0.0, 1.0), sensory_shape=(5, 2), variant="genotype")
        kw.update(bad)
        with pytest.raises(ValueError):
            aurora_qd.Search(**kw)
    with pytest.raises(FileNotFoundError):
        aurora_qd.resume(tmp_path / "no-run")
    with pytest.raises(FileNotFoundError):
        aurora_qd.Encoder.load(tmp_path / "missing.json")
    with pytest.raises(FileNotFoundError):
        aurora_qd.Run.open(tmp_path / "nothing")
    with pytest.raises(ValueError, match="no initial population"):
        aurora_qd.run(tmp_path / "dead", ballistic__gene_max=0.1)


def test_ctrl_c_stops_a_run_that_resume_then_finishes_identically(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    aurora_qd.run(tmp_path / "whole", generations=3000, figures=False)
    out = tmp_path / "stopped"
    script = f"import aurora_qd; aurora_qd.run({str(out)!r}, generations=3000, figures=False)"
    child = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    start = time.monotonic()
    while not (out / "checkpoints").is_dir() and child.poll() is None:
        assert time.monotonic() - start < 60, "the run never started"
        time.sleep(0.01)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    if child.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert "KeyboardInterrupt" in err and "interrupted after generation" in err, err
    assert not (out / "archive.csv").exists()
    aurora_qd.resume(out, figures=False)
    assert (out / "archive.csv").read_text() == (tmp_path / "whole" / "archive.csv").read_text()
