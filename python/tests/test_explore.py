"""`Run.explore()` (issue 28): the explorer page of a run made from Python, its own task's
saved sensory data on the page, and bad input. The page's drawing is tested in a real
browser by tests/browser/test_explore.py."""

import base64
import json
import zlib

import numpy as np
import pandas as pd
import pytest

import aurora_qd

GENERATIONS = 8


def point_robot(genotypes):
    """A point steered by 5 (vx, vy) pairs held for 4 steps each; its ground truth is where
    it ends."""
    g = np.asarray(genotypes)
    path = np.cumsum(np.repeat(g.reshape(len(g), 5, 2), 4, axis=1) / 20.0, axis=1)
    return path, path[:, -1]


def own_run(out):
    s = aurora_qd.Search(genotype_len=10, gene_bounds=(-1, 1), sensory_shape=(20, 2),
                         variant="incremental", encoder="mlp", generations=GENERATIONS,
                         threads=1, out=out)
    while s.generation < GENERATIONS:
        path, truth = point_robot(s.ask())
        s.tell(path, ground_truth=truth)
    return s.finish()


def page_data(path):
    """The page's data, with its bulk (which follows the program) put back in place."""
    html = path.read_text()

    def element(id):
        tag = f'<script type="application/json" id="{id}">'
        start = html.index(tag) + len(tag)
        return json.loads(html[start:html.index("</script>", start)])

    data, bulk = element("aurora-data"), element("aurora-bulk")
    data["trajectories"] = bulk["trajectories"]
    for s, r in zip(data["snapshots"], bulk["reconstructions"]):
        s["reconstruction"] = r
    return data


def unpack(q, steps, channels, interleaved):
    """The page's quantised trajectories (`Quantised` in src/plot/explore/mod.rs) as rows in
    the task's layout."""
    planes = np.frombuffer(zlib.decompress(base64.b64decode(q["deltas"])), np.uint8)
    n = q["count"]
    deltas = planes[:n].astype(np.uint32) | planes[n:].astype(np.uint32) << 8
    q16 = np.cumsum(deltas.reshape(-1, channels, steps), axis=2) % 65536
    lo, hi = np.array(q["lo"]), np.array(q["hi"])
    values = lo[None, :, None] + q16 / 65535 * (hi - lo)[None, :, None]
    order = (0, 2, 1) if interleaved else (0, 1, 2)
    return values.transpose(order).reshape(len(values), -1)


def test_a_python_run_of_its_own_task_shows_the_sensory_data_it_saved(tmp_path):
    run = own_run(tmp_path / "own")
    page = run.explore()
    assert page == run.path / "explore.html"
    data = page_data(page)
    assert data["run"]["own_task"] is True
    sensory = data["sensory"]
    assert (sensory["steps"], sensory["channels"]) == (20, 2)
    snapshots = data["snapshots"]
    archives = sorted((run.path / "archives").glob("g*[0-9].csv"),
                      key=lambda p: int(p.stem[1:]))
    assert len(snapshots) == len(archives) + 1
    for s, file in zip(snapshots, archives + [run.path / "archive.csv"]):
        assert s["size"] == len(pd.read_csv(file)), file
    # The final snapshot's trajectories are sensory.csv's rows (to the quantisation step).
    last = snapshots[-1]
    genotype = np.frombuffer(base64.b64decode(last["genotype"]), "<u4")
    trajectories = unpack(data["trajectories"], 20, 2, sensory["layout"] == "interleaved")
    saved = pd.read_csv(run.path / "sensory.csv").to_numpy()
    span = np.array(data["trajectories"]["hi"]) - np.array(data["trajectories"]["lo"])
    assert np.abs(trajectories[genotype] - saved).max() <= span.max() / 65535
    # ... and their point robot's paths, worked out again here from the genes.
    genes = run.archive[[f"g{i}" for i in range(10)]].to_numpy()
    path, _ = point_robot(genes)
    expected = path.reshape(len(genes), -1) if sensory["layout"] == "interleaved" else \
        path.transpose(0, 2, 1).reshape(len(genes), -1)
    assert np.abs(trajectories[genotype] - expected).max() <= span.max() / 65535 + 1e-12


def test_a_built_in_run_from_python_explores_and_an_existing_page_is_kept(tmp_path):
    run = aurora_qd.run(tmp_path / "run", generations=3, figures=False)
    out = tmp_path / "page.html"
    out.write_text("mine")
    with pytest.raises(ValueError, match="already exists; pass --force"):
        run.explore(out)
    assert out.read_text() == "mine"
    assert run.explore(out, force=True) == out
    assert page_data(out)["run"]["variant"] == "handcoded"
    # snapshots=1: the last alone (archive.csv, at the run's last generation).
    run.explore(out, force=True, snapshots=1)
    assert [s["generation"] for s in page_data(out)["snapshots"]] == [2]
    with pytest.raises(ValueError, match="snapshots must be at least 0"):
        run.explore(out, force=True, snapshots=-1)


def test_a_foreign_directory_is_refused_with_one_line(tmp_path):
    (tmp_path / "notes.txt").write_text("not a run")
    with pytest.raises(ValueError, match="is not a run directory") as e:
        aurora_qd.Run(tmp_path).explore()
    assert "\n" not in str(e.value)
    assert not (tmp_path / "explore.html").exists()
