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
from typing import TYPE_CHECKING, Any, Literal, Mapping, Optional, Union, overload

import numpy as np
import numpy.typing as npt

from . import _core

if TYPE_CHECKING:  # pandas is imported when a DataFrame is asked for
    import pandas as pd

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["run", "resume", "Run", "Search", "Encoder", "PathLike", "__version__"]

#: A path argument: a ``str`` or any ``os.PathLike`` (``pathlib.Path``).
PathLike = Union[str, "os.PathLike[str]"]
#: A float64 numpy array.
Floats = npt.NDArray[np.float64]

#: The package's version, from the workspace's ``Cargo.toml`` (one source for the crate,
#: the binary's ``aurora --version`` and the wheel).
__version__: str = _core.__version__


def _settings(settings: Optional[Mapping[str, Any]],
              keywords: Mapping[str, Any]) -> dict[str, Any]:
    """Nested settings from ``settings`` and ``a__b`` keywords (``None`` values dropped)."""
    out: dict[str, Any] = {}

    def put(path: list[str], value: Any) -> None:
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


def _floats(array: Any, shape: tuple[int, ...], what: str) -> bytes:
    a = np.ascontiguousarray(array, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}; got {a.shape}")
    return a.tobytes()


def _array(raw: bytes, shape: tuple[int, ...]) -> Floats:
    return np.frombuffer(raw, dtype=np.float64).reshape(shape).copy()


def run(
    out: PathLike,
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

    Parameters
    ----------
    out : str or os.PathLike
        The run directory to write (created; see ``docs/output-files.md``).
    variant : str
        ``"handcoded"``, ``"genotype"``, ``"pretrained"``, ``"incremental"``, ``"random"``
        or ``"full-random"`` (``aurora run --help`` describes each).
    encoder : str or None
        The learned variants' encoder: ``"ae"``, ``"mlp"``, ``"lstm"``, ``"gru"``,
        ``"seq2seq"``, ``"lstm-thesis-code"`` or ``"cnn"`` (images); ``None`` takes the
        task's default.
    task : str
        ``"ballistic"``, ``"air-hockey"`` or ``"maze"``.
    preset : str
        ``"thesis"``, ``"cully2019"``, ``"thesis-code"`` or ``"aurora-csc"``.
    seed : int
        The run's seed; the same settings and seed give byte-identical files.
    quiet : bool
        No progress bar (the default here; ``False`` draws the one ``aurora run`` draws).
    threads : int
        Worker threads, 0 for one per core; the results do not depend on it.
    force : bool
        Replace an existing run directory ``out``.
    figures : bool
        Draw the figures at the end.
    settings : mapping or None
        More ``config.toml`` keys, dotted (``{"network.learning_rate": 1e-3}``) or nested.
    **keywords
        More ``config.toml`` keys as keywords, a dotted key written with a double
        underscore (``generations=500``, ``ballistic__gene_min=0.05``).

    Returns
    -------
    Run
        The opened run directory.

    Raises
    ------
    ValueError
        A setting is unknown, of the wrong type or out of range (the message is the one
        ``aurora run`` prints), or ``out`` holds something else and ``force`` is false.
    KeyboardInterrupt
        Ctrl-C, once the run has saved a checkpoint (:func:`resume` continues it). The
        GIL is released while the run works.
    """
    table = _settings(settings, keywords)
    table.update({"variant": variant, "task": task, "preset": preset, "seed": seed})
    if encoder is not None:
        table["encoder"] = encoder
    _core.run_dir(os.fspath(out), _json(table), quiet=quiet,
                  threads=_count("threads", threads, 0), force=force, figures=figures)
    return Run.open(out)


def resume(out: PathLike, *, quiet: bool = True, threads: int = 0,
           figures: bool = True) -> "Run":
    """Continue the run in ``out`` from its newest checkpoint (``aurora resume``).

    A complete run is left as it is.

    Parameters
    ----------
    out : str or os.PathLike
        A run directory written by :func:`run` or ``aurora run``.
    quiet, threads, figures
        As for :func:`run`.

    Returns
    -------
    Run
        The opened run directory.

    Raises
    ------
    ValueError
        ``out`` holds no run, or its checkpoint is damaged or of another version.
    """
    _core.run_dir(os.fspath(out), None, quiet=quiet, threads=_count("threads", threads, 0),
                  figures=figures)
    return Run.open(out)


class Run:
    """A run directory, read lazily.

    ``config`` is a dict; ``metrics``, ``archive`` and ``reference`` are pandas DataFrames
    with the CSV files' columns; ``trainings`` maps a generation to its training's epochs;
    ``model(generation)`` is an :class:`Encoder`. ``docs/output-files.md`` describes every
    file and column.

    Parameters
    ----------
    path : str or os.PathLike
        The run directory; not checked (:meth:`open` checks it).
    """

    def __init__(self, path: PathLike):
        self.path = Path(path)

    @classmethod
    def open(cls, path: PathLike) -> "Run":
        """Open the run directory ``path``.

        Parameters
        ----------
        path : str or os.PathLike
            A run directory (``aurora run``'s, :func:`run`'s or :meth:`Search.finish`'s).

        Raises
        ------
        FileNotFoundError
            ``path`` holds no ``config.toml``.
        """
        run = cls(path)
        if not (run.path / "config.toml").is_file():
            raise FileNotFoundError(f"{run.path} holds no run (no config.toml)")
        return run

    def _csv(self, name: str) -> "pd.DataFrame":
        import pandas as pd

        file = self.path / name
        if not file.is_file():
            raise FileNotFoundError(f"{file} does not exist")
        return pd.read_csv(file)

    @property
    def config(self) -> dict[str, Any]:
        """The resolved configuration, as ``config.toml`` holds it (nested dicts)."""
        with open(self.path / "config.toml", "rb") as f:
            return tomllib.load(f)

    @property
    def complete(self) -> bool:
        """Whether the run finished (its ``archive.csv`` is written)."""
        return _core.is_complete(os.fspath(self.path))

    @property
    def metrics(self) -> "pd.DataFrame":
        """``metrics.csv``: one row per generation (``FileNotFoundError`` before the first)."""
        return self._csv("metrics.csv")

    @property
    def archive(self) -> "pd.DataFrame":
        """``archive.csv``: the final archive, one row per member (``FileNotFoundError``
        until the run is complete)."""
        return self._csv("archive.csv")

    @property
    def reference(self) -> "pd.DataFrame":
        """``reference.csv``: the reference distribution (columns ``gt0, gt1``) that KLC and
        coverage compare against."""
        return self._csv("reference.csv")

    def _numbered(self, prefix: str, suffix: str) -> dict[int, Path]:
        found = {}
        for file in self.path.glob(f"{prefix}*{suffix}"):
            number = file.name[len(prefix):-len(suffix)]
            if number.isdigit():
                found[int(number)] = file
        return dict(sorted(found.items()))

    @property
    def trainings(self) -> "dict[int, pd.DataFrame]":
        """Each training's epochs (``training-<G>.csv``), by the generation it followed."""
        import pandas as pd

        return {g: pd.read_csv(f) for g, f in self._numbered("training-", ".csv").items()}

    def model(self, generation: Optional[int] = None) -> "Encoder":
        """The encoder after a training.

        Parameters
        ----------
        generation : int or None
            The generation the training followed (its ``model-<G>.json``); ``None``: the
            newest.

        Raises
        ------
        FileNotFoundError
            The run has no model (a variant without a learned encoder) or none of that
            generation (the message lists those it has).
        """
        models = self._numbered("model-", ".json")
        if not models:
            raise FileNotFoundError(f"{self.path} holds no model (not a learned variant?)")
        if generation is None:
            generation = max(models)
        if generation not in models:
            raise FileNotFoundError(
                f"{self.path} has no model of generation {generation}; it has {sorted(models)}")
        return Encoder.load(models[generation])

    def explore(self, out: Optional[PathLike] = None, *, force: bool = False,
                snapshots: Optional[int] = None) -> Path:
        """Write the run's explorer page, as ``aurora explore`` does.

        One self-contained HTML file with the linked ground-truth and latent scatters, the
        snapshots, the metric curves and each member's trajectory and reconstruction; it
        opens in any browser, offline. A run of a task of your own shows the sensory data
        it saved. In a notebook, ``IPython.display.IFrame(str(path), 1400, 900)`` shows it.

        Parameters
        ----------
        out : str, os.PathLike or None
            The page's file; ``None``: ``<run>/explore.html``.
        force : bool
            Replace an existing page.
        snapshots : int or None
            Show at most this many of the run's snapshots, spread evenly with the last among
            them; ``0``: every one; ``None``: as many as keep the values the page is built
            from within 2 GB of memory (every one of a ballistic run's, two of a long maze
            run's), as ``aurora explore --snapshots`` says.

        Returns
        -------
        pathlib.Path
            The page's path.

        Raises
        ------
        ValueError
            The directory holds no run, a damaged one, or ``out`` exists and ``force`` is
            false.
        """
        snapshots = None if snapshots is None else _count("snapshots", snapshots, 0)
        path, _summary = _core.explore(os.fspath(self.path),
                                       None if out is None else os.fspath(out), bool(force),
                                       snapshots)
        return Path(path)

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r})"


class Encoder:
    """A saved encoder (a run's ``model-<G>.json``).

    It encodes trajectories of shape (n, steps, channels) to latent codes of shape
    (n, latent) and reconstructs them, in float64. Make one with :meth:`load` or
    :meth:`Run.model`.

    Parameters
    ----------
    core : aurora_qd._core.Encoder
        The native encoder (what :meth:`load` reads).
    """

    def __init__(self, core: "_core.Encoder"):
        self._core = core

    @classmethod
    def load(cls, model_json: PathLike) -> "Encoder":
        """Read a model file written by a run.

        Parameters
        ----------
        model_json : str or os.PathLike
            A run's ``model-<G>.json``.

        Raises
        ------
        ValueError
            The file is not an aurora model or is damaged.
        FileNotFoundError
            There is no such file.
        """
        return cls(_core.Encoder.load(os.fspath(model_json)))

    @property
    def sensory_shape(self) -> tuple[int, int]:
        """(steps, channels) of the trajectories it reads."""
        steps, channels = self._core.sensory_shape
        return steps, channels

    @property
    def latent_dim(self) -> int:
        """The size of a latent code."""
        return self._core.latent_dim

    def _rows(self, sensory: npt.ArrayLike) -> tuple[bytes, int]:
        a = np.ascontiguousarray(sensory, dtype=np.float64)
        n = a.shape[0] if a.ndim else 0
        return _floats(a, (n,) + self.sensory_shape, "sensory"), n

    def encode(self, sensory: npt.ArrayLike) -> Floats:
        """Latent codes of trajectories.

        Parameters
        ----------
        sensory : array_like, shape (n, steps, channels)
            Trajectories in their own units (converted to float64).

        Returns
        -------
        numpy.ndarray, float64, shape (n, latent)

        Raises
        ------
        ValueError
            A wrong shape, or a value that is not finite (the message names its row).
        """
        raw, n = self._rows(sensory)
        return _array(self._core.encode(raw, n), (n, self._core.latent_dim))

    def reconstruct(self, sensory: npt.ArrayLike) -> Floats:
        """The autoencoder's reconstructions of trajectories.

        Parameters
        ----------
        sensory : array_like, shape (n, steps, channels)

        Returns
        -------
        numpy.ndarray, float64, shape (n, steps, channels)
            In the trajectories' own units.

        Raises
        ------
        ValueError
            A wrong shape, or a value (or its reconstruction) that is not finite.
        """
        raw, n = self._rows(sensory)
        return _array(self._core.reconstruct(raw, n), (n,) + self.sensory_shape)


class Search:
    """The AURORA search as an ask/tell loop.

    With ``task="ballistic"``, ``"air-hockey"`` or ``"maze"`` the built-in simulator is
    available to :meth:`step`; otherwise describe your own task with ``genotype_len``,
    ``gene_bounds`` and ``sensory_shape``, and evaluate what :meth:`ask` gives yourself.

    A task of your own gets defaults that adapt to it: the novelty threshold starts from
    the initial population's descriptors (``initial_threshold="vat"``), and retraining
    follows the preset's schedule scaled to ``generations`` (its default: 1000), unless
    those settings are given.

    Parameters
    ----------
    task : str or None
        A built-in task (``"ballistic"``, ``"air-hockey"``, ``"maze"``), or ``None`` for
        a task of your own, declared by the next three.
    genotype_len : int
        Genes per genotype (at least 1).
    gene_bounds : (float, float)
        The interval every gene lives in, lo < hi.
    sensory_shape : (int, int)
        (steps, channels) of each evaluation's sensory data.
    ground_truth_bounds : ((float, float), (float, float))
        The box of the two ground-truth dimensions, which the coverage and QD metrics'
        grids bin.
    fitness_bounds : (float, float) or None
        (f_min, f_max) of a task of your own with a fitness (higher is better); then every
        :meth:`tell` passes ``fitness``.
    variant : str
        As for :func:`run`; ``"incremental"`` by default.
    encoder : str or None
        The learned variants' encoder; ``"lstm"`` by default.
    preset : str
        As for :func:`run`.
    seed : int
        The search's seed.
    reference : array_like, shape (m, 2), or None
        Ground truths of a reference distribution: turns on the KLC and coverage metrics.
    threads : int
        Worker threads (0: one per core); results do not depend on it.
    out : str, os.PathLike or None
        A run directory to write as the search goes (``aurora run``'s files plus the
        archive's sensory data), which ``aurora plot``, ``compare`` and ``analyse`` read;
        :meth:`finish` completes it.
    force : bool
        Replace an existing ``out``.
    settings : mapping or None
        More ``config.toml`` keys, as for :func:`run` (``use_fitness=True`` makes the
        archive's rules read the fitness).
    **keywords
        More ``config.toml`` keys, as for :func:`run`.

    Raises
    ------
    ValueError
        A setting is unknown or out of range, a task of your own is not fully declared,
        a variant the task cannot serve (``handcoded`` without a ground truth), or
        ``out`` holds something else and ``force`` is false.
    """

    def __init__(
        self,
        *,
        task: Optional[str] = None,
        genotype_len: Optional[int] = None,
        gene_bounds: Optional[tuple[float, float]] = None,
        sensory_shape: Optional[tuple[int, int]] = None,
        ground_truth_bounds: tuple[tuple[float, float], tuple[float, float]] = (
            (-1.0, 1.0), (-1.0, 1.0)),
        fitness_bounds: Optional[tuple[float, float]] = None,
        variant: str = "incremental",
        encoder: Optional[str] = "lstm",
        preset: str = "thesis",
        seed: int = 1,
        reference: Optional[npt.ArrayLike] = None,
        threads: int = 0,
        out: Optional[PathLike] = None,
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

    def ask(self) -> Floats:
        """The next genotypes to evaluate.

        The batches come in a fixed order: the ``pretrained`` encoder's dataset, the
        initial population (and replacements for its dead draws), then each generation's
        offspring.

        Returns
        -------
        numpy.ndarray, float64, shape (n, genotype_len)

        Raises
        ------
        ValueError
            ``ask`` was called twice without a :meth:`tell`.
        """
        n = self._core.asked
        if n is not None:
            steps, channels = self._core.sensory_shape
            raise ValueError(
                f"ask was called twice without a tell; tell the sensory data of the {n} "
                f"genotypes asked first, shape ({n}, {steps}, {channels})")
        raw, n, g = self._core.ask()
        return _array(raw, (n, g))

    def tell(self, sensory: npt.ArrayLike, *, ground_truth: Optional[npt.ArrayLike] = None,
             alive: Optional[npt.ArrayLike] = None,
             fitness: Optional[npt.ArrayLike] = None) -> Optional[dict[str, Any]]:
        """The evaluations of the last :meth:`ask`.

        Training, re-encoding and the threshold rules happen here.

        Parameters
        ----------
        sensory : array_like, shape (n, steps, channels)
            What each genotype did, converted to float64.
        ground_truth : array_like, shape (n, 2), or None
            Each evaluation's ground truth (needed by ``handcoded`` and the metrics).
        alive : array_like of bool, shape (n,), or None
            Which rows are live; dead rows are not read (``None``: all live).
        fitness : array_like, shape (n,), or None
            Each evaluation's fitness (higher is better): required when the task declares
            ``fitness_bounds``, refused otherwise; every live value finite and inside the
            bounds.

        Returns
        -------
        dict or None
            The generation's metrics row (``generation``, ``size``, ``threshold``,
            ``added``, ``replaced``, ``rejected``, ``rmse``, ``dropped``, the coverage and
            fitness metrics where they exist, ...), or ``None`` for the batches before the
            first generation.

        Raises
        ------
        ValueError
            No ask came first, a wrong shape or row count, a value that is not finite
            (the message names its row), or a fitness missing, unexpected or out of bounds.
        """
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

    def step(self) -> Optional[dict[str, Any]]:
        """One ask, evaluation with the built-in task's simulator (in parallel), and tell.

        Returns
        -------
        dict or None
            As :meth:`tell` returns.

        Raises
        ------
        ValueError
            The task is your own (drive it with :meth:`ask` and :meth:`tell`), or an ask
            is waiting for its tell.
        """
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

    @overload
    def data(self, return_type: Literal["dict"] = ...) -> dict[str, Floats]: ...

    @overload
    def data(self, return_type: Literal["pandas"]) -> "pd.DataFrame": ...

    def data(self, return_type: str = "dict") -> "dict[str, Floats] | pd.DataFrame":
        """Every member of the archive.

        Parameters
        ----------
        return_type : {"dict", "pandas"}
            A dict of float64 arrays, ``genes`` (n, genotype_len), ``ground_truth`` (n, 2),
            ``descriptor`` (n, latent), ``curiosity`` (n,) and, for a task with a fitness,
            ``fitness`` (n,); or a DataFrame with ``archive.csv``'s columns.

        Raises
        ------
        ValueError
            Another ``return_type``.
        """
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

    @overload
    def metrics(self, return_type: Literal["pandas"] = ...) -> "pd.DataFrame": ...

    @overload
    def metrics(self, return_type: Literal["dict"]) -> dict[str, Floats]: ...

    def metrics(self, return_type: str = "pandas") -> "pd.DataFrame | dict[str, Floats]":
        """The generations' rows so far, as ``metrics.csv`` holds them.

        Parameters
        ----------
        return_type : {"pandas", "dict"}
            A DataFrame, or a dict of column name to a float64 array of shape
            (generations,) in which empty cells are NaN.

        Raises
        ------
        ValueError
            Another ``return_type``.
        """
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

    def trainings(self) -> list[dict[str, Any]]:
        """Each training since the search was made or loaded.

        Returns
        -------
        list of dict
            Each with its ``generation``, ``epochs``, ``loss_first`` and ``loss_last``,
            ``relative_rmse`` (the reconstruction RMSE over the data's own spread),
            ``code_spread``, ``collapsed``, ``dropped`` (by the re-insertion, of
            ``size_before``), ``threshold_before`` and ``threshold_after``, and its
            ``lines`` (the training's line of ``log.txt``, then one line per warning).
        """
        return self._core.trainings()

    def finish(self) -> "Run":
        """Complete the run directory given as ``out``.

        Writes the final ``metrics.csv``, ``archive.csv``, ``sensory.csv`` and the figures.

        Returns
        -------
        Run
            The opened run directory.

        Raises
        ------
        ValueError
            The search records to no run directory (pass ``out=`` to :class:`Search`).
        """
        return Run.open(self._core.finish())

    def archive_csv(self) -> str:
        """The archive as ``aurora run`` writes ``archive.csv``, as one string."""
        return self._core.archive_csv()

    def encode(self, sensory: npt.ArrayLike) -> Floats:
        """Latent codes of trajectories with the current encoder.

        Parameters
        ----------
        sensory : array_like, shape (n, steps, channels)

        Returns
        -------
        numpy.ndarray, float64, shape (n, latent)

        Raises
        ------
        ValueError
            A variant without a trained encoder, a wrong shape, or a value that is not
            finite.
        """
        steps, channels = self._core.sensory_shape
        a = np.ascontiguousarray(sensory, dtype=np.float64)
        raw = _floats(a, (a.shape[0], steps, channels), "sensory")
        codes = np.frombuffer(self._core.encode(raw, a.shape[0]), dtype=np.float64)
        return codes.reshape(a.shape[0], -1).copy()

    def save(self, path: PathLike, *, overwrite: bool = False) -> None:
        """Save the search (aurora's checkpoint format), between generations.

        Parameters
        ----------
        path : str or os.PathLike
            The checkpoint file, written atomically.
        overwrite : bool
            Replace ``path`` even when it is not an aurora checkpoint.

        Raises
        ------
        FileExistsError
            ``path`` exists, is not an aurora checkpoint (an earlier save), and
            ``overwrite`` is false.
        ValueError
            An ask is waiting for its tell.
        """
        self._core.save(os.fspath(path), bool(overwrite))

    @classmethod
    def load(cls, path: PathLike, *, threads: int = 0) -> "Search":
        """A search saved by :meth:`save`; it continues bit for bit.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.
        threads : int
            Worker threads (0: one per core); results do not depend on it.

        Raises
        ------
        ValueError
            The file is not a checkpoint, is damaged, or is of another format version.
        FileNotFoundError
            There is no such file.
        """
        return cls._wrap(_core.Search.load(os.fspath(path), _count("threads", threads, 0)))
