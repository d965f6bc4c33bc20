"""Writes python/notebooks/*.ipynb from the cells below, outputs stripped.

    python scripts/make_notebooks.py

The notebooks are generated so that their code is reviewed as code; ``python/tests/
test_notebooks.py`` checks that the committed files are what this script writes, executes
them small, and ``test_package.py`` runs ``mypy --strict`` on their code.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent
NOTEBOOKS = HERE.parent / "python" / "notebooks"

TUTORIAL = [
    ("markdown", """# aurora_qd: AURORA on a task of your own

AURORA (Cully 2019) searches for controllers whose behaviours differ, where "differ" is
learned: an autoencoder, retrained again and again during the run, turns each controller's
sensory data into a short latent code, and the archive keeps controllers whose codes are
novel. This notebook runs it on a robot arm written in numpy, by ask and tell:

1. the task; 2. an incremental run with the `lstm` encoder; 3. the archive and its latent
space; 4. fitness; 5. save and resume; 6. the run directory; 7. the explorer page.

The first cell holds the parameters; the tests execute this notebook with smaller ones."""),
    ("code", """GENERATIONS = 300  # the tests run 20
SEED = 1
OUT = "tutorial-run"  # the run directory this notebook writes (replaced if it exists)""",
     ["parameters"]),
    ("markdown", """## 1. A task in numpy

A two-link planar arm (links 1 and 0.8 long) moves its two joints from start angles to end
angles over 20 steps. A genotype is those four angles in units of π, genes in [−1, 1]. Its
sensory data is the fingertip's path, shape (20, 2); its ground truth, which only the
metrics and plots read, is where the fingertip ends; its fitness is minus the energy the
move costs (the sum of squared angle changes), so higher is better and 0 is standing still."""),
    ("code", """from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt

import aurora_qd

Floats = npt.NDArray[np.float64]
STEPS = 20
LINKS = (1.0, 0.8)
#: The most a move can cost: both joints turn 2π in 19 steps.
MAX_ENERGY = 2 * (2 * np.pi) ** 2 / (STEPS - 1)


def simulate(genes: Floats) -> tuple[Floats, float]:
    \"\"\"The fingertip's path, shape (STEPS, 2), and the move's energy.\"\"\"
    w = np.linspace(0.0, 1.0, STEPS)[:, None]
    angles = np.pi * ((1 - w) * genes[:2] + w * genes[2:])
    shoulder, elbow = angles[:, 0], angles[:, 0] + angles[:, 1]
    tip = np.stack([LINKS[0] * np.cos(shoulder) + LINKS[1] * np.cos(elbow),
                    LINKS[0] * np.sin(shoulder) + LINKS[1] * np.sin(elbow)], axis=1)
    return tip, float(np.sum(np.diff(angles, axis=0) ** 2))


def evaluate(genotypes: Floats) -> tuple[Floats, Floats]:
    \"\"\"Paths (n, STEPS, 2) and fitness (n,) of a batch of genotypes.\"\"\"
    results = [simulate(g) for g in genotypes]
    return np.stack([path for path, _ in results]), -np.array([e for _, e in results])


print(aurora_qd.__version__, simulate(np.zeros(4))[1])  # standing still costs nothing"""),
    ("markdown", """## 2. An incremental run with `lstm`, by ask and tell

`Search` declares the task (genes, their bounds, the sensory shape, the ground truth's box,
the fitness bounds) and the variant: `incremental` retrains the encoder during the run, on
the archive's own data. `ask()` gives genotypes; `tell()` takes what they did and returns
the generation's metrics row (`None` for the initial population). `out=` makes it write a
run directory as `aurora run` does. Other settings are `config.toml`'s keys."""),
    ("code", """def advance(search: aurora_qd.Search, until: int) -> None:
    \"\"\"Ask, simulate and tell up to generation ``until``.\"\"\"
    while search.generation < until:
        genotypes = search.ask()
        paths, fitness = evaluate(genotypes)
        row = search.tell(paths, ground_truth=paths[:, -1], fitness=fitness)
        if row is not None and row["generation"] % 50 == 0:
            print(f"generation {row['generation']}: archive {row['size']}, "
                  f"grid coverage {row['grid_coverage']:.2f}, QD-score {row['qd_score']:.0f}")


def make(encoder: str, out: str | None, settings: dict[str, Any]) -> aurora_qd.Search:
    return aurora_qd.Search(genotype_len=4, gene_bounds=(-1.0, 1.0), sensory_shape=(STEPS, 2),
                            ground_truth_bounds=((-1.8, 1.8), (-1.8, 1.8)),
                            fitness_bounds=(-MAX_ENERGY, 0.0), variant="incremental",
                            encoder=encoder, generations=GENERATIONS, seed=SEED, out=out,
                            force=True, settings=settings)


# 32 hidden units rather than the thesis's 128: these paths are 20 steps of 2 values.
search = make("lstm", OUT, {"network.hidden": 32})
advance(search, GENERATIONS // 2)
search.save("tutorial.ckpt", overwrite=True)  # for section 5
advance(search, GENERATIONS)"""),
    ("markdown", """Each training reports in one line how far its loss fell, how well the encoder
reconstructs the data (RMSE over the data's own spread: 1 is no better than the mean path)
and how spread its codes are, with a warning when it learnt little."""),
    ("code", """for training in search.trainings():
    print("\\n".join(training["lines"]))"""),
    ("markdown", """On this arm the recurrent encoder learns little: its loss barely falls and its codes
stay close together, and the lines say so. The remedy they point to is another network: the
`ae` encoder (the section-9 convolutional autoencoder) learns these smooth paths well. The
same search with it, for comparison (no run directory):"""),
    ("code", """ae = make("ae", None, {})
advance(ae, GENERATIONS)
for s, name in ((search, "lstm"), (ae, "ae")):
    row = s.metrics(return_type="dict")
    print(f"{name}: archive {len(s)}, grid coverage {row['grid_coverage'][-1]:.2f}, "
          f"last training's relative RMSE {s.trainings()[-1]['relative_rmse']:.2f}")"""),
    ("markdown", """## 3. The archive and its latent space

Each member has a ground truth (where the fingertip ended) and a descriptor (its latent
code). Coloured by the angle of the ground truth around the origin, the same colours
should appear in the same proportions in both views when the latent space is a good map of
the behaviours."""),
    ("code", """def draw(s: aurora_qd.Search, title: str) -> None:
    data = s.data()
    gt, code = data["ground_truth"], data["descriptor"]
    colour = np.arctan2(gt[:, 1], gt[:, 0])
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.5))
    left.scatter(gt[:, 0], gt[:, 1], c=colour, cmap="hsv", s=4)
    left.set(title=f"{title}: ground truth (fingertip's end)", xlabel="x", ylabel="y")
    right.scatter(code[:, 0], code[:, 1], c=colour, cmap="hsv", s=4)
    right.set(title=f"{title}: latent codes", xlabel="latent 1", ylabel="latent 2")
    plt.show()


draw(search, "lstm")
draw(ae, "ae")"""),
    ("markdown", """## 4. Fitness

The task declared a fitness, so every metrics row records the field's quality numbers:
the best and mean fitness, the QD-score (the sum of fitness above the lower bound), and on
a 30 × 30 grid of the ground truth the grid mean fitness and QD-score. `use_fitness=True`
would also let the archive's rules prefer the fitter of two close controllers (here it
only records)."""),
    ("code", """history = ae.metrics()
fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
a.plot(history["generation"], history["qd_score"])
a.set(xlabel="generation", ylabel="QD-score")
b.plot(history["generation"], history["grid_mean_fitness"])
b.set(xlabel="generation", ylabel="grid mean fitness")
plt.show()
best = int(np.argmax(ae.data()["fitness"]))
print("the cheapest move in the archive:", ae.data()["genes"][best])"""),
    ("markdown", """## 5. Save and resume

`save()` writes the search's whole state between generations; `Search.load()` continues it
bit for bit. The checkpoint written halfway through the run above, continued to the end,
gives the same archive as the run that was never interrupted."""),
    ("code", """resumed = aurora_qd.Search.load("tutorial.ckpt")
advance(resumed, GENERATIONS)
assert resumed.archive_csv() == search.archive_csv()
print(f"resumed at generation {GENERATIONS // 2}: the same {len(resumed)} members")"""),
    ("markdown", """## 6. The run directory

`finish()` writes the final files and figures of the run directory given as `out` and
returns it as a `Run`: its `config`, `metrics`, `archive` (pandas DataFrames with the CSV
columns), `trainings` and `model()`, the encoder of any training. `aurora plot`, `aurora
compare` and `aurora analyse shuffle` read the same directory from the command line."""),
    ("code", """run = search.finish()
print(run, "complete:", run.complete)
print(sorted(p.name for p in Path(OUT).iterdir() if not p.name.startswith(".")))
archive = run.archive
print(archive.head())
encoder = run.model()
genes = archive[[f"g{i}" for i in range(4)]].to_numpy()
codes = encoder.encode(evaluate(genes)[0])
print("largest difference between the saved model's codes and the archive's:",
      float(np.abs(codes - archive[["bd0", "bd1"]].to_numpy()).max()))"""),
    ("markdown", """## 7. The explorer page

`Run.explore()` writes one self-contained HTML page of the run (`aurora explore DIR` from
the command line): the ground-truth and latent scatters linked, a slider over the
snapshots, the metric curves, and for a clicked member its genes, its trajectory (here the
sensory data the run saved) with the encoder's reconstruction, and its nearest latent
neighbours. It opens offline in any browser; the cell below shows it inline."""),
    ("code", """import os

from IPython.display import IFrame

page = run.explore(force=True)
print(page, f"{page.stat().st_size / 1e6:.1f} MB")
IFrame(os.path.relpath(page), width=1400, height=900)"""),
]

THESIS_FIGURE = [
    ("markdown", """# The thesis's Figure 4.5 from `aurora_qd.run`

Figure 4.5 of the thesis plots the repertoire size per generation of the four methods of
the original AURORA paper on the ballistic task: hand-coded descriptors, the genotype as
descriptor, and AURORA-AE pretrained and incremental. `aurora_qd.run` runs what `aurora
run` runs and returns the run directory, whose `metrics` hold one row per generation.

The thesis ran 5000 generations and pretrained on a 100 × 100 grid of genotypes; the first
cell's budget is smaller so that the notebook finishes in minutes (the tests run it with 20
generations and a 20 × 20 grid)."""),
    ("code", """GENERATIONS = 1000
PRETRAIN_GRID = 100  # the pretrained encoder's dataset: a PRETRAIN_GRID² grid of genotypes
SEED = 1
OUT = "thesis-figure"  # its run directories (replaced if they exist)""", ["parameters"]),
    ("code", """import matplotlib.pyplot as plt

import aurora_qd

VARIANTS = {"handcoded": "hand-coded", "genotype": "genotype",
            "pretrained": "AURORA-AE pretrained", "incremental": "AURORA-AE incremental"}
runs = {v: aurora_qd.run(f"{OUT}/{v}", variant=v, task="ballistic", seed=SEED,
                         generations=GENERATIONS, pretrain_grid=PRETRAIN_GRID, force=True,
                         figures=False)
        for v in VARIANTS}
for v, r in runs.items():
    print(f"{VARIANTS[v]}: {len(r.archive)} members after {GENERATIONS} generations")"""),
    ("code", """fig, ax = plt.subplots(figsize=(7, 4.5))
for v, r in runs.items():
    m = r.metrics
    ax.plot(m["generation"], m["size"], label=VARIANTS[v])
ax.set(xlabel="generation", ylabel="repertoire size", title="Figure 4.5: repertoire size")
ax.legend()
plt.show()"""),
]


def notebook(cells: list) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata = {"kernelspec": {"display_name": "Python 3", "language": "python",
                                  "name": "python3"},
                   "language_info": {"name": "python"}}
    for i, (kind, source, *tags) in enumerate(cells):
        make = nbformat.v4.new_markdown_cell if kind == "markdown" else nbformat.v4.new_code_cell
        # Fixed cell ids, so that the file this script writes is the same every time.
        cell = make(source, id=f"cell-{i}")
        if tags:
            cell.metadata["tags"] = tags[0]
        nb.cells.append(cell)
    nbformat.validate(nb)
    return nb


def texts() -> dict[str, str]:
    """Each notebook's file name and its text, as this script writes it."""
    out = {}
    for name, cells in (("tutorial.ipynb", TUTORIAL), ("thesis_figure.ipynb", THESIS_FIGURE)):
        nb = notebook(cells)
        out[name] = nbformat.writes(nb, version=4) + "\n"
    return out


if __name__ == "__main__":
    NOTEBOOKS.mkdir(exist_ok=True)
    for name, text in texts().items():
        (NOTEBOOKS / name).write_text(text)
        print(f"wrote {NOTEBOOKS / name}", file=sys.stderr)
