"""AURORA quality-diversity search with learned behaviour descriptors, from Python.

The search itself is aurora's Rust core (``aurora_qd._core``); this module gives it numpy
and pandas faces:

- :func:`run` and :func:`resume` run what ``aurora run`` and ``aurora resume`` run, into a
  run directory, with the GIL released (Ctrl-C stops a run after its current generation,
  with a checkpoint; :func:`resume` continues it).
- :class:`Run` opens a run directory: its config, metrics, archive, reference, trainings and
  models as dicts, pandas DataFrames and :class:`Encoder` objects.
- :class:`Search` is the ask/tell loop for your own simulator: ``ask()`` gives genotypes,
  ``tell(sensory, ground_truth=..., alive=...)`` takes what they did.
- :class:`Encoder` is a saved encoder: ``encode`` and ``reconstruct`` trajectories.

Settings are the keys of a run's ``config.toml``, as keywords; a dotted key is written with
a double underscore (``ballistic__gene_min=0.05``) or given in ``settings={...}``. Bad input
raises ``ValueError`` (or ``FileNotFoundError``) with the message ``aurora`` prints.
"""

from __future__ import annotations

import json
import math
import operator
import os
import sys
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from . import _core

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["run", "resume", "Run", "Search", "Encoder"]


def _settings(settings: Optional[Mapping[str, Any]], keywords: Mapping[str, Any]) -> dict:
    """Nested settings from ``settings`` and ``a__b`` keywords (``None`` values dropped)."""
    out: dict = {}

    def put(path: list, value: Any) -> None:
        at = out
        for part in path[:-1]:
            at = at.setdefault(part, {})
            if not isinstance(at, dict):
                raise ValueError(f"setting {'.'.join(path)} is under a key that is not a table")
        at[path[-1]] = value

    for key, value in dict(settings or {}).items():
        if value is not None:
            put(key.split("."), value)
    for key, value in keywords.items():
        if value is not None:
            put(key.split("__"), value)
    return out


# JSON has no NaN or infinity: such a float crosses as {_NON_FINITE: "nan" | "inf" | "-inf"},
# so that the core refuses it with the message `aurora` gives (the native half reads it back).
_NON_FINITE = "$non-finite-float"


def _json(table: Mapping[str, Any]) -> str:
    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [plain(x) for x in v]
        if isinstance(v, np.generic):
            return plain(v.item())
        if isinstance(v, os.PathLike):
            return os.fspath(v)
        if isinstance(v, float) and not math.isfinite(v):
            return {_NON_FINITE: repr(v)}
        return v

    return json.dumps(plain(table), allow_nan=False)


def _count(name: str, value: Any, least: int) -> int:
    """A non-negative integer argument for the core: ``ValueError`` below ``least`` (rather
    than an ``OverflowError`` on its way in); sizes beyond any machine's reach the core as
    the largest it takes, which it refuses with its own message."""
    try:
        n = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, not {type(value).__name__}") from None
    if n < least:
        raise ValueError(f"{name} must be at least {least} (got {n})")
    return min(n, sys.maxsize)


def _floats(array: Any, shape: tuple, what: str) -> bytes:
    a = np.ascontiguousarray(array, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}; got {a.shape}")
    return a.tobytes()


def _array(raw: bytes, shape: tuple) -> np.ndarray:
    return np.frombuffer(raw, dtype=np.float64).reshape(shape).copy()


def run(
    out: "str | os.PathLike",
    *,
    variant: str = "handcoded",
    encoder: Optional[str] = None,
    task: str = "ballistic",
    preset: str = "thesis",
    seed: int = 1,
    quiet: bool = True,
    threads: int = 0,
    force: bool = False,
    figures: bool = True,
    settings: Optional[Mapping[str, Any]] = None,
    **keywords: Any,
) -> "Run":
    """Run AURORA into the run directory ``out`` (what ``aurora run --out OUT`` runs).

    ``variant``, ``encoder``, ``task``, ``preset`` and ``seed`` are the run's main settings;
    any other ``config.toml`` key is a keyword (``generations=500``,
    ``ballistic__gene_min=0.05``) or an entry of ``settings``. ``threads`` (0: one per core)
    does not change the results; ``force`` replaces an existing run directory; ``figures``
    draws them at the end. The GIL is released while the run works; Ctrl-C raises
    ``KeyboardInterrupt`` once the run has saved its state, and :func:`resume` continues it.
    Returns the opened :class:`Run`.
    """
    table = _settings(settings, keywords)
    table.update({"variant": variant, "task": task, "preset": preset, "seed": seed})
    if encoder is not None:
        table["encoder"] = encoder
    _core.run_dir(os.fspath(out), _json(table), quiet=quiet,
                  threads=_count("threads", threads, 0), force=force, figures=figures)
    return Run.open(out)


def resume(out: "str | os.PathLike", *, quiet: bool = True, threads: int = 0,
           figures: bool = True) -> "Run":
    """Continue the run in ``out`` from its newest checkpoint (``aurora resume``); a complete
    run is left as it is. Returns the opened :class:`Run`."""
    _core.run_dir(os.fspath(out), None, quiet=quiet, threads=_count("threads", threads, 0),
                  figures=figures)
    return Run.open(out)


class Run:
    """A run directory, read lazily: ``config`` (dict), ``metrics`` and ``archive`` (pandas
    DataFrames with the CSV columns), ``reference`` (DataFrame ``gt0, gt1``), ``trainings``
    (dict generation -> DataFrame of epochs) and ``model(generation)``."""

    def __init__(self, path: "str | os.PathLike"):
        """A run directory at ``path``, not checked (:meth:`open` checks it)."""
        self.path = Path(path)

    @classmethod
    def open(cls, path: "str | os.PathLike") -> "Run":
        """Open the run directory ``path`` (it must hold a ``config.toml``)."""
        run = cls(path)
        if not (run.path / "config.toml").is_file():
            raise FileNotFoundError(f"{run.path} holds no run (no config.toml)")
        return run

    def _csv(self, name: str):
        import pandas as pd

        file = self.path / name
        if not file.is_file():
            raise FileNotFoundError(f"{file} does not exist")
        return pd.read_csv(file)

    @property
    def config(self) -> dict:
        """The resolved configuration, as ``config.toml`` holds it."""
        with open(self.path / "config.toml", "rb") as f:
            return tomllib.load(f)

    @property
    def complete(self) -> bool:
        """Whether the run finished (its ``archive.csv`` is written)."""
        return _core.is_complete(os.fspath(self.path))

    @property
    def metrics(self):
        """``metrics.csv``: one row per generation."""
        return self._csv("metrics.csv")

    @property
    def archive(self):
        """``archive.csv``: the final archive, one row per member."""
        return self._csv("archive.csv")

    @property
    def reference(self):
        """``reference.csv``: the reference distribution the metrics compare against."""
        return self._csv("reference.csv")

    def _numbered(self, prefix: str, suffix: str) -> dict:
        found = {}
        for file in self.path.glob(f"{prefix}*{suffix}"):
            number = file.name[len(prefix):-len(suffix)]
            if number.isdigit():
                found[int(number)] = file
        return dict(sorted(found.items()))

    @property
    def trainings(self) -> dict:
        """Each training's epochs (``training-<G>.csv``), by the generation it followed."""
        import pandas as pd

        return {g: pd.read_csv(f) for g, f in self._numbered("training-", ".csv").items()}

    def model(self, generation: Optional[int] = None) -> "Encoder":
        """The encoder after the training of ``generation`` (the newest when ``None``)."""
        models = self._numbered("model-", ".json")
        if not models:
            raise FileNotFoundError(f"{self.path} holds no model (not a learned variant?)")
        if generation is None:
            generation = max(models)
        if generation not in models:
            raise FileNotFoundError(
                f"{self.path} has no model of generation {generation}; it has {sorted(models)}")
        return Encoder.load(models[generation])

    def explore(self, out: "str | os.PathLike | None" = None, *, force: bool = False) -> Path:
        """Write the run's explorer page, as ``aurora explore`` does: one self-contained HTML
        file (``<run>/explore.html`` unless ``out``) with the linked ground-truth and latent
        scatters, the snapshots, the metric curves and each member's trajectory and
        reconstruction; it opens in any browser, offline. A run of a task of your own shows
        the sensory data it saved. An existing file is replaced only with ``force``; returns
        the page's path. In a notebook, ``IPython.display.IFrame(str(path), 1400, 900)``
        shows it."""
        path, _summary = _core.explore(os.fspath(self.path),
                                       None if out is None else os.fspath(out), bool(force))
        return Path(path)

    def __repr__(self) -> str:
        """``Run('<path>')``."""
        return f"Run({str(self.path)!r})"


class Encoder:
    """A saved encoder (``model-<G>.json``): latent codes and reconstructions of
    trajectories of shape (n, steps, channels)."""

    def __init__(self, core: "_core.Encoder"):
        """Wraps the native encoder; use :meth:`load`."""
        self._core = core

    @classmethod
    def load(cls, model_json: "str | os.PathLike") -> "Encoder":
        """Read a model file written by a run."""
        return cls(_core.Encoder.load(os.fspath(model_json)))

    @property
    def sensory_shape(self) -> tuple:
        """(steps, channels) of the trajectories it reads."""
        return tuple(self._core.sensory_shape)

    def _rows(self, sensory: Any) -> tuple:
        a = np.ascontiguousarray(sensory, dtype=np.float64)
        n = a.shape[0] if a.ndim else 0
        return _floats(a, (n,) + self.sensory_shape, "sensory"), n

    def encode(self, sensory: Any) -> np.ndarray:
        """Latent codes, shape (n, latent), of trajectories of shape (n, steps, channels)."""
        raw, n = self._rows(sensory)
        return _array(self._core.encode(raw, n), (n, self._core.latent_dim))

    def reconstruct(self, sensory: Any) -> np.ndarray:
        """Reconstructions, shape (n, steps, channels), in the trajectories' units."""
        raw, n = self._rows(sensory)
        return _array(self._core.reconstruct(raw, n), (n,) + self.sensory_shape)


class Search:
    """The AURORA search as an ask/tell loop.

    With ``task="ballistic"``, ``"air-hockey"`` or ``"maze"`` the built-in simulator is available to
    ``step()``; otherwise describe your own task with ``genotype_len``, ``gene_bounds``
    (every gene's interval) and ``sensory_shape=(steps, channels)``, and evaluate what
    ``ask()`` gives yourself. ``reference`` (an (m, 2) array of ground truths) turns on the
    KLC and coverage metrics, binned over ``ground_truth_bounds``. A task with a fitness
    (higher is better) declares ``fitness_bounds=(f_min, f_max)`` and tells each
    evaluation's fitness; it is recorded (QD-score, grid mean fitness, ...) and, with
    ``use_fitness=True``, read by the archive's rules. Other settings are the
    ``config.toml`` keys, as for :func:`run`.

    A task of your own gets defaults that adapt to it: the novelty threshold starts from
    the initial population's descriptors (``initial_threshold="vat"``), and retraining
    follows the preset's schedule scaled to ``generations`` (its default: 1000), unless
    those settings are given. ``out`` makes the search write a run directory as it goes
    (``aurora run``'s files, plus the archive's sensory data), which ``aurora plot``,
    ``compare`` and ``analyse shuffle`` read; :meth:`finish` completes it. ``metrics()``
    gives the generations' rows and ``trainings()`` each training's numbers and log lines.
    """

    def __init__(
        self,
        *,
        task: Optional[str] = None,
        genotype_len: Optional[int] = None,
        gene_bounds: Optional[tuple] = None,
        sensory_shape: Optional[tuple] = None,
        ground_truth_bounds: tuple = ((-1.0, 1.0), (-1.0, 1.0)),
        fitness_bounds: Optional[tuple] = None,
        variant: str = "incremental",
        encoder: Optional[str] = "lstm",
        preset: str = "thesis",
        seed: int = 1,
        reference: Any = None,
        threads: int = 0,
        out: "Optional[str | os.PathLike]" = None,
        force: bool = False,
        settings: Optional[Mapping[str, Any]] = None,
        **keywords: Any,
    ):
        table = _settings(settings, keywords)
        table.update({"variant": variant, "preset": preset, "seed": seed})
        if variant in ("incremental", "pretrained") and encoder is not None:
            table["encoder"] = encoder
        declared = None
        if task is None:
            if genotype_len is None or gene_bounds is None or sensory_shape is None:
                raise ValueError(
                    "a task of your own needs genotype_len, gene_bounds and sensory_shape "
                    "(or name a built-in task: task='ballistic' or 'air-hockey')")
            steps, channels = sensory_shape
            (g0, g1), (h0, h1) = ground_truth_bounds
            fit = None
            if fitness_bounds is not None:
                fit = (float(fitness_bounds[0]), float(fitness_bounds[1]))
            declared = (_count("genotype_len", genotype_len, 1),
                        (float(gene_bounds[0]), float(gene_bounds[1])),
                        _count("the steps of sensory_shape", steps, 1),
                        _count("the channels of sensory_shape", channels, 1),
                        ((float(g0), float(g1)), (float(h0), float(h1))),
                        fit)
        else:
            if fitness_bounds is not None:
                raise ValueError(
                    f"fitness_bounds is for a task of your own; the built-in task {task!r} "
                    "declares its own")
            table["task"] = task
        ref = None
        if reference is not None:
            r = np.ascontiguousarray(reference, dtype=np.float64)
            ref = _floats(r, (r.shape[0], 2), "reference")
        self._core = _core.Search(_json(table), declared, ref, _count("threads", threads, 0))
        if out is not None:
            self._core.record_to(os.fspath(out), force=force)

    @classmethod
    def _wrap(cls, core: "_core.Search") -> "Search":
        """A Search around an existing native one (what :meth:`load` returns)."""
        s = cls.__new__(cls)
        s._core = core
        return s

    def ask(self) -> np.ndarray:
        """The next genotypes to evaluate, shape (n, genotype_len), float64."""
        n = self._core.asked
        if n is not None:
            steps, channels = self._core.sensory_shape
            raise ValueError(
                f"ask was called twice without a tell; tell the sensory data of the {n} "
                f"genotypes asked first, shape ({n}, {steps}, {channels})")
        raw, n, g = self._core.ask()
        return _array(raw, (n, g))

    def tell(self, sensory: Any, *, ground_truth: Any = None, alive: Any = None,
             fitness: Any = None) -> Optional[dict]:
        """The evaluations of the last ``ask()``: ``sensory`` of shape (n, steps, channels),
        ``ground_truth`` (n, 2) or None, ``alive`` a boolean mask of length n (dead rows are
        not read), ``fitness`` a float64 array of shape (n,) (higher is better; required
        when the task declares ``fitness_bounds``, refused otherwise; each live value must be
        finite and inside the bounds). Returns the generation's metrics row, or None for the
        batches before the first generation (the pretraining dataset, the initial
        population)."""
        n = self._core.asked
        if n is None:
            raise ValueError("tell was called without an ask; ask for the genotypes to evaluate first")
        steps, channels = self._core.sensory_shape
        raw = _floats(sensory, (n, steps, channels), "sensory")
        mask = None
        if alive is not None:
            mask = [bool(v) for v in np.asarray(alive, dtype=bool).reshape(-1)]
        gt = None if ground_truth is None else _floats(ground_truth, (n, 2), "ground_truth")
        fit = None if fitness is None else _floats(fitness, (n,), "fitness")
        return self._core.tell(raw, n, gt, mask, fit)

    def step(self) -> Optional[dict]:
        """One ask, evaluation with the built-in task's simulator (in parallel), and tell."""
        return self._core.step()

    @property
    def generation(self) -> int:
        """The next generation to run."""
        return self._core.generation

    @property
    def threshold(self) -> float:
        """The novelty threshold l."""
        return self._core.threshold

    def __len__(self) -> int:
        """The archive's size."""
        return len(self._core)

    def data(self, return_type: str = "dict"):
        """Every member's genes, ground truth, descriptor, curiosity and (a task with a
        fitness) fitness, as a dict of arrays (``return_type="dict"``) or a pandas DataFrame
        (``"pandas"``, columns as in ``archive.csv``)."""
        d = self._core.data()
        n, g, k = d["n"], d["genotype_len"], d["descriptor_dim"]
        out = {
            "genes": _array(d["genes"], (n, g)),
            "ground_truth": _array(d["ground_truth"], (n, 2)),
            "descriptor": _array(d["descriptor"], (n, k)),
            "curiosity": _array(d["curiosity"], (n,)),
        }
        if "fitness" in d:
            out["fitness"] = _array(d["fitness"], (n,))
        if return_type == "dict":
            return out
        if return_type == "pandas":
            import pandas as pd

            columns = {f"g{i}": out["genes"][:, i] for i in range(g)}
            columns.update({f"gt{i}": out["ground_truth"][:, i] for i in range(2)})
            columns.update({f"bd{i}": out["descriptor"][:, i] for i in range(k)})
            columns["curiosity"] = out["curiosity"]
            if "fitness" in out:
                columns["fitness"] = out["fitness"]
            return pd.DataFrame(columns)
        raise ValueError(f"return_type must be 'dict' or 'pandas', not {return_type!r}")

    def metrics(self, return_type: str = "pandas"):
        """The generations' rows so far, as ``metrics.csv`` holds them: a pandas DataFrame
        (``return_type="pandas"``) or a dict of column name to numpy array (``"dict"``; empty
        cells are NaN)."""
        text = self._core.metrics_csv()
        if return_type == "pandas":
            import io

            import pandas as pd

            return pd.read_csv(io.StringIO(text))
        if return_type == "dict":
            lines = text.splitlines()
            names = lines[0].split(",")
            rows = [[float(v) if v else np.nan for v in line.split(",")] for line in lines[1:]]
            values = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
            return {name: values[:, i] for i, name in enumerate(names)}
        raise ValueError(f"return_type must be 'pandas' or 'dict', not {return_type!r}")

    def trainings(self) -> list:
        """Each training since the search was made or loaded: a dict of its ``generation``,
        ``epochs``, ``loss_first`` and ``loss_last``, ``relative_rmse`` (the reconstruction
        RMSE over the data's own spread), ``code_spread``, ``collapsed``, ``dropped`` (by the
        re-insertion, of ``size_before``), ``threshold_before``/``threshold_after`` and its
        ``lines`` (the training's line of ``log.txt``, then one line per warning)."""
        return self._core.trainings()

    def finish(self) -> "Run":
        """Completes the run directory given as ``out``: the final ``metrics.csv``,
        ``archive.csv``, ``sensory.csv`` and the figures. Returns the opened :class:`Run`."""
        return Run.open(self._core.finish())

    def archive_csv(self) -> str:
        """The archive as ``aurora run`` writes ``archive.csv``."""
        return self._core.archive_csv()

    def encode(self, sensory: Any) -> np.ndarray:
        """Latent codes of trajectories (n, steps, channels) with the current encoder."""
        steps, channels = self._core.sensory_shape
        a = np.ascontiguousarray(sensory, dtype=np.float64)
        raw = _floats(a, (a.shape[0], steps, channels), "sensory")
        codes = np.frombuffer(self._core.encode(raw, a.shape[0]), dtype=np.float64)
        return codes.reshape(a.shape[0], -1).copy()

    def save(self, path: "str | os.PathLike", *, overwrite: bool = False) -> None:
        """Save the search (aurora's checkpoint format), between generations. An existing
        file is replaced only when it is an aurora checkpoint (an earlier save), or when
        ``overwrite`` is true; otherwise ``FileExistsError``."""
        self._core.save(os.fspath(path), bool(overwrite))

    @classmethod
    def load(cls, path: "str | os.PathLike", *, threads: int = 0) -> "Search":
        """A search saved by :meth:`save`; it continues bit for bit."""
        return cls._wrap(_core.Search.load(os.fspath(path), _count("threads", threads, 0)))
