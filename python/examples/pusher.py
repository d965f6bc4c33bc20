"""AURORA on a third task, from Python: MuJoCo's Pusher (Gymnasium's ``Pusher-v5``).

A genotype is an open-loop controller: 14 genes in [-1, 1], the 7 joint torques at the
start of a 50-step episode and at its end (scaled to the action range [-2, 2], linearly
interpolated in between). The sensory data is the object's (x, y) every 2 steps (25 steps
of 2 channels), its final position the ground truth, and its fitness minus the episode's
control cost (Pusher-v5's own ``reward_ctrl``, −0.1·|a|² a step, summed: in [−140, 0]). The
search is ``incremental`` with a small ``lstm`` encoder; every genotype that ``ask()`` gives
is simulated here and told back, with its fitness. ``--use-fitness`` lets the archive keep
the cheaper of two close controllers; the fitness is recorded either way (QD-score, grid
mean fitness in the metrics rows).

    python python/examples/pusher.py --generations 50 --out pusher

draws the archive into ``pusher/pusher-archive.png`` and prints what a generation costs,
split into simulation and search (ask, tell, training).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import aurora_qd

EPISODE_STEPS = 50
RECORD_EVERY = 2
RECORDS = EPISODE_STEPS // RECORD_EVERY
#: The object's (x, y) in the observation of Pusher-v5.
OBJECT = slice(17, 19)
#: The fitness's bounds: Pusher-v5's control cost weighs |a|² by 0.1, and each of the 7
#: torques is at most 2 in magnitude, so a step costs at most 0.1·7·4 = 2.8.
FITNESS_BOUNDS = (-2.8 * EPISODE_STEPS, 0.0)


def actions(genes: np.ndarray) -> np.ndarray:
    """The controller's torques, shape (50, 7): start and end torques, interpolated."""
    start, end = genes[:7], genes[7:]
    w = np.linspace(0.0, 1.0, EPISODE_STEPS)[:, None]
    return (2.0 * ((1.0 - w) * start + w * end)).astype(np.float32)


def episode(env, genes: np.ndarray) -> tuple:
    """The object's path (25, 2), final position (2,) and fitness (minus the control cost)
    under one controller. Every episode starts from the same state (reset seed 0), so a
    genotype's behaviour is a function of its genes."""
    obs, _ = env.reset(seed=0)
    path = np.empty((RECORDS, 2))
    fitness = 0.0
    for t, action in enumerate(actions(genes)):
        obs, _, _, _, info = env.step(action)
        fitness += info["reward_ctrl"]
        if t % RECORD_EVERY == RECORD_EVERY - 1:
            path[t // RECORD_EVERY] = obs[OBJECT]
    return path, path[-1], fitness


def main(generations: int = 20, offspring: int = 200, initial_population: int = 200,
         seed: int = 1, out: "str | Path" = "pusher", quiet: bool = False,
         use_fitness: bool = False) -> dict:
    """Runs the search and returns its figures: generations, archive size, the last metrics
    row, and seconds spent simulating and searching."""
    import gymnasium as gym

    env = gym.make("Pusher-v5")
    search = aurora_qd.Search(
        genotype_len=14, gene_bounds=(-1.0, 1.0), sensory_shape=(RECORDS, 2),
        ground_truth_bounds=((-2.0, 2.0), (-2.0, 2.0)), fitness_bounds=FITNESS_BOUNDS,
        use_fitness=use_fitness, variant="incremental",
        encoder="lstm", network__hidden=32, training__epochs=20,
        retrain_after=[g for g in (5, 15, 35, 75) if g < generations],
        offspring=offspring, initial_population=initial_population, seed=seed)
    simulated = searched = 0.0
    episodes = 0
    last = None
    while search.generation < generations:
        t0 = time.perf_counter()
        genotypes = search.ask()
        t1 = time.perf_counter()
        sensory = np.empty((len(genotypes), RECORDS, 2))
        truth = np.empty((len(genotypes), 2))
        fitness = np.empty(len(genotypes))
        for i, genes in enumerate(genotypes):
            sensory[i], truth[i], fitness[i] = episode(env, genes)
        t2 = time.perf_counter()
        row = search.tell(sensory, ground_truth=truth, fitness=fitness)
        t3 = time.perf_counter()
        simulated += t2 - t1
        searched += (t1 - t0) + (t3 - t2)
        episodes += len(genotypes)
        if row is not None:
            last = row
            if not quiet:
                print(f"generation {row['generation']}: archive {row['size']}, "
                      f"{row['offspring_evaluated']} episodes, max fitness "
                      f"{row['max_fitness']:.2f}, QD-score {row['qd_score']:.0f}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figure = draw(search, out / "pusher-archive.png")
    report = {
        "generations": generations,
        "archive": len(search),
        "metrics": last,
        "episodes": episodes,
        "simulation_seconds": simulated,
        "search_seconds": searched,
        "seconds_per_episode": simulated / max(episodes, 1),
        "figure": figure,
    }
    if not quiet:
        print(f"{episodes} episodes: {simulated:.1f} s simulating "
              f"({1000 * report['seconds_per_episode']:.2f} ms each), {searched:.1f} s "
              f"searching (ask, tell and training); archive {len(search)}; {figure}")
    return report


def draw(search: "aurora_qd.Search", path: Path) -> Path:
    """The archive's final object positions, coloured by their first latent coordinate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = search.data()
    fig, ax = plt.subplots(figsize=(6, 5))
    points = ax.scatter(data["ground_truth"][:, 0], data["ground_truth"][:, 1], s=6,
                        c=data["descriptor"][:, 0], cmap="viridis")
    fig.colorbar(points, label="latent 1")
    ax.set(xlabel="object final x", ylabel="object final y",
           title=f"Pusher-v5: {len(search)} controllers")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--offspring", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="pusher")
    parser.add_argument("--use-fitness", action="store_true",
                        help="let the archive keep the cheaper of two close controllers")
    a = parser.parse_args()
    main(a.generations, a.offspring, seed=a.seed, out=a.out, use_fitness=a.use_fitness)
