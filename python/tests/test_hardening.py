"""The Python API under hostile input: sizes that cannot fit, ranges that overflow, values JSON
cannot hold, files that are not ours; and property tests (hypothesis) of every entry point that
takes user input. The contract: a run, or a clear exception (ValueError, TypeError, an OSError
for files), never an aborted interpreter, an internal error, a hang or a touched file."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings, strategies as st

import aurora_qd

# ---- specific defects ------------------------------------------------------------------------


def test_sizes_that_cannot_fit_are_refused_before_anything_is_drawn():
    with pytest.raises(ValueError, match=r"GiB of memory .*set by offspring"):
        aurora_qd.Search(task="ballistic", variant="handcoded", offspring=10**11)
    for genes in [10**11, 2 * 10**9]:
        with pytest.raises(ValueError, match=r"GiB of memory"):
            aurora_qd.Search(genotype_len=genes, gene_bounds=(0.0, 1.0), sensory_shape=(5, 2),
                             variant="genotype")
    with pytest.raises(ValueError, match=r"set by network.hidden"):
        aurora_qd.Search(task="ballistic", variant="incremental", encoder="lstm",
                         network__hidden=1_000_000)


def test_gene_ranges_and_references_that_overflow_or_hold_nothing_are_refused():
    with pytest.raises(ValueError, match=r"gene bounds \[-1e308, 1e308\]"):
        aurora_qd.Search(genotype_len=2, gene_bounds=(-1e308, 1e308), sensory_shape=(5, 2),
                         variant="genotype")
    with pytest.raises(ValueError, match="ballistic.gene_max − ballistic.gene_min"):
        aurora_qd.Search(task="ballistic", variant="handcoded", ballistic__gene_min=-1e308,
                         ballistic__gene_max=1e308)
    for reference, says in [(np.zeros((0, 2)), "empty"),
                            (np.array([[0.0, 0.0], [np.nan, 0.1]]), "reference point 1")]:
        with pytest.raises(ValueError, match=says):
            aurora_qd.Search(task="ballistic", variant="handcoded", reference=reference)
    with pytest.raises(ValueError, match="csc_alpha × csc_target must be below 1"):
        aurora_qd.Search(task="ballistic", variant="handcoded", threshold_rule="csc",
                         csc_alpha=1e308)


def test_values_json_cannot_hold_get_the_clis_messages(tmp_path):
    with pytest.raises(ValueError, match=r"threshold must be a number > 0 \(got NaN\)"):
        aurora_qd.run(tmp_path / "nan", threshold=float("nan"))
    with pytest.raises(ValueError, match=r"ballistic.gene_scale must be a finite number \(got inf\)"):
        aurora_qd.run(tmp_path / "inf", ballistic__gene_scale=np.float64("inf"))
    assert not (tmp_path / "nan").exists() and not (tmp_path / "inf").exists()


def test_a_refused_thread_count_leaves_no_run_directory_behind(tmp_path):
    with pytest.raises(ValueError, match="more than this machine can use"):
        aurora_qd.run(tmp_path / "r", generations=2, threads=10**6)
    assert not (tmp_path / "r").exists()
    for bad in [-1, -(10**30)]:
        with pytest.raises(ValueError, match=r"threads must be at least 0"):
            aurora_qd.run(tmp_path / "r", generations=2, threads=bad)
    with pytest.raises(ValueError, match="more than this machine can use"):
        aurora_qd.run(tmp_path / "r", generations=2, threads=10**30)
    with pytest.raises(TypeError, match="threads must be an integer"):
        aurora_qd.Search(task="ballistic", variant="handcoded", threads=1.5)
    with pytest.raises(ValueError, match="genotype_len must be at least 1"):
        aurora_qd.Search(genotype_len=-3, gene_bounds=(0.0, 1.0), sensory_shape=(5, 2),
                         variant="genotype")
    # The retry runs.
    run = aurora_qd.run(tmp_path / "r", generations=2, threads=1, figures=False)
    assert run.complete


def test_save_replaces_only_a_checkpoint_unless_asked(tmp_path):
    s = aurora_qd.Search(task="ballistic", variant="handcoded", threads=1)
    while s.generation < 2:
        s.step()
    mine = tmp_path / "notes.txt"
    mine.write_text("keep me")
    with pytest.raises(FileExistsError, match="not an aurora checkpoint; pass overwrite=True"):
        s.save(mine)
    assert mine.read_text() == "keep me"
    with pytest.raises(IsADirectoryError):
        s.save(tmp_path)
    saved = tmp_path / "s.ckpt"
    s.save(saved)
    s.step()
    s.save(saved)  # an earlier save is a checkpoint: replaced
    assert aurora_qd.Search.load(saved).generation == 3
    s.save(mine, overwrite=True)
    assert aurora_qd.Search.load(mine).generation == 3


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A short incremental run: its model file and the sensory data of its archive."""
    out = tmp_path_factory.mktemp("trained") / "r"
    run = aurora_qd.run(out, variant="incremental", generations=3, training__epochs=3,
                        figures=False, threads=1)
    return run


def test_codes_that_are_not_finite_are_refused(trained):
    encoder = trained.model()
    rows = np.zeros((2, 50, 2))
    rows[1, 3, 0] = 1e308
    with pytest.raises(ValueError, match=r"row 1: its latent code is not finite"):
        encoder.encode(rows)
    with pytest.raises(ValueError, match=r"row 1: its reconstruction is not finite"):
        encoder.reconstruct(rows)
    assert np.isfinite(encoder.encode(rows[:1])).all()


def test_an_edited_model_file_is_refused(trained, tmp_path):
    model = json.loads(next(trained.path.glob("model-*.json")).read_text())
    model["shape"]["latent"] = 3
    edited = tmp_path / "model-0.json"
    edited.write_text(json.dumps(model))
    with pytest.raises(ValueError, match="2-D latent.*damaged or was edited"):
        aurora_qd.Encoder.load(edited)


# ---- property tests ----------------------------------------------------------------------------

SETTING_KEYS = ["offspring", "initial_population", "initial_batches", "threshold", "epsilon",
                "network__hidden", "network__latent", "pretrain_grid", "csc_alpha", "csc_target",
                "threshold_rule", "training__epochs", "seed", "mutation_rate", "retrain_after",
                "ballistic__gene_min", "ballistic__gene_max", "ballistic__gene_scale", "no_such"]

values = st.one_of(
    st.integers(min_value=1, max_value=300),
    st.floats(min_value=1e-4, max_value=1.0),
    st.integers(min_value=-3, max_value=400),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["thesis", "csc", "vat", "fixed", "", "x"]),
    st.booleans(),
    st.lists(st.integers(min_value=-2, max_value=100), max_size=3),
)
setting_tables = st.dictionaries(st.sampled_from(SETTING_KEYS), values, max_size=3)
counts = st.one_of(st.integers(min_value=1, max_value=20), st.integers(min_value=-3, max_value=40),
                   st.integers())
bounds = st.one_of(st.just((-1.0, 1.0)), st.just((-1e308, 1e308)),
                   st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                             st.floats(allow_nan=True, allow_infinity=True)))
threads = st.sampled_from([0, 1, 2, -1, 10**6, 10**30])

#: Exceptions the contract allows: what the user must fix.
REFUSALS = (ValueError, TypeError)


def refused_in_one_line(e):
    message = str(e)
    assert message and "\n" not in message, message
    assert "internal error" not in message, message


def small(keywords, declared):
    """Whether a search of these settings asks for little enough to be driven here."""
    def size(key, default):
        v = keywords.get(key, default)
        return v if isinstance(v, int) and not isinstance(v, bool) and v >= 1 else None

    sizes = [size("offspring", 200), size("initial_population", 200), size("initial_batches", 1),
             size("pretrain_grid", 100), size("network__hidden", 8), size("network__latent", 2)]
    if None in sizes or sizes[1] * sizes[2] > 2000 or sizes[0] > 2000 or sizes[3] > 100:
        return False
    if sizes[4] > 64 or sizes[5] > 64:
        return False
    if declared:
        genes, (steps, channels) = declared["genotype_len"], declared["sensory_shape"]
        return genes * steps * channels <= 500
    return True


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(keywords=setting_tables,
       variant=st.sampled_from(["handcoded", "genotype", "incremental", "pretrained", "nope"]),
       own=st.booleans(), genes=counts, steps=counts, channels=counts, gene_bounds=bounds,
       threads=threads, data=st.data())
def test_a_search_of_any_settings_starts_or_is_refused(keywords, variant, own, genes, steps,
                                                        channels, gene_bounds, threads, data):
    keywords = dict(keywords, training__epochs=2)
    declared = None
    if own:
        declared = dict(genotype_len=genes, gene_bounds=gene_bounds,
                        sensory_shape=(steps, channels))
    try:
        if declared:
            s = aurora_qd.Search(**declared, variant=variant, encoder="mlp", threads=threads,
                                 **keywords)
        else:
            s = aurora_qd.Search(task="ballistic", variant=variant, encoder="mlp",
                                 threads=threads, **keywords)
    except REFUSALS as e:
        refused_in_one_line(e)
        event("refused")
        return
    if not small(keywords, declared):
        event("started, too large to drive here")
        return
    event("started and driven")
    # One batch of evaluations the caller makes up, good or bad.
    genotypes = s.ask()
    n = len(genotypes)
    steps, channels = s._core.sensory_shape
    sensory = data.draw(st.sampled_from(["zeros", "random", "nan", "huge", "wrong"]))
    arrays = {
        "zeros": np.zeros((n, steps, channels)),
        "random": np.random.default_rng(0).normal(size=(n, steps, channels)),
        "nan": np.full((n, steps, channels), np.nan),
        "huge": np.full((n, steps, channels), 1e308),
        "wrong": np.zeros((n, steps + 1, channels)),
    }
    truth = np.zeros((n, 2))
    try:
        s.tell(arrays[sensory], ground_truth=truth)
    except REFUSALS as e:
        refused_in_one_line(e)


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(min_value=0, max_value=3),
       fill=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.floats(min_value=-1e3, max_value=1e3),
                      st.sampled_from([1e308, -1e308, 1e300])),
       shape=st.sampled_from([(50, 2), (50, 3), (49, 2)]))
def test_an_encoder_encodes_any_array_or_refuses_it(trained, rows, fill, shape):
    encoder = trained.model()
    array = np.full((rows,) + shape, fill)
    for method in (encoder.encode, encoder.reconstruct):
        try:
            out = method(array)
        except REFUSALS as e:
            refused_in_one_line(e)
        else:
            assert len(out) == rows and np.isfinite(out).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(keywords=setting_tables, variant=st.sampled_from(["handcoded", "genotype", "x"]),
       threads=threads)
def test_a_run_of_any_settings_completes_or_is_refused_and_leaves_nothing(tmp_path_factory,
                                                                          keywords, variant,
                                                                          threads):
    out = tmp_path_factory.mktemp("run") / "r"
    keywords = {k: v for k, v in keywords.items()
                if k not in ("offspring", "initial_population", "pretrain_grid")}
    try:
        run = aurora_qd.run(out, variant=variant, generations=2, threads=threads,
                            figures=False, **keywords)
    except REFUSALS as e:
        refused_in_one_line(e)
        assert not out.exists(), "a refused run left its directory"
        event("refused")
    else:
        assert run.complete
        event("ran")
