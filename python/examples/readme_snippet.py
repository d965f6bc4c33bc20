"""The README's first Python snippet, measured: a point steered by 5 (vx, vy) pairs held
for 5 steps each (25 steps of 2 channels), searched with learned descriptors
(``incremental``) and with its ground truth as the descriptor (``handcoded``), over 3 seeds
on the same budget; prints each run's grid coverage of the ground truth (spec section 16)
and the learned run's share of the hand-coded one's.

    python python/examples/readme_snippet.py --generations 100 --encoder ae
"""

from __future__ import annotations

import argparse

import numpy as np
import numpy.typing as npt

import aurora_qd


def simulate(genes: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The point's path, shape (25, 2): 5 velocities in [-1, 1]² held 5 steps each, from the
    origin; it ends within [-1, 1]²."""
    path: npt.NDArray[np.float64] = np.cumsum(np.repeat(genes.reshape(5, 2), 5, axis=0), axis=0)
    return path / 25


def search(variant: str, encoder: str, generations: int, seed: int) -> "aurora_qd.Search":
    """The snippet's search, for ``variant`` (and ``encoder`` where learned: ``handcoded``
    reads none)."""
    s = aurora_qd.Search(genotype_len=10, gene_bounds=(-1, 1), sensory_shape=(25, 2),
                         ground_truth_bounds=((-1, 1), (-1, 1)), variant=variant,
                         encoder=encoder, generations=generations, seed=seed)
    while s.generation < generations:
        genotypes = s.ask()
        sensory = np.stack([simulate(g) for g in genotypes])
        s.tell(sensory, ground_truth=sensory[:, -1])
    return s


def main(generations: int = 100, encoder: str = "ae",
         seeds: int = 3) -> list[tuple[int, float, float, float]]:
    """Rows of (seed, hand-coded coverage, learned coverage, ratio)."""
    rows = []
    print(f"seed | handcoded grid coverage | incremental ({encoder}) grid coverage | ratio")
    for seed in range(1, seeds + 1):
        hand, learned = (float(search(v, encoder, generations, seed).metrics()["grid_coverage"].iloc[-1])
                         for v in ("handcoded", "incremental"))
        rows.append((seed, hand, learned, learned / hand))
        print(f"{seed} | {hand:.3f} | {learned:.3f} | {learned / hand:.2f}")
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--encoder", default="ae")
    parser.add_argument("--seeds", type=int, default=3)
    a = parser.parse_args()
    main(a.generations, a.encoder, a.seeds)
