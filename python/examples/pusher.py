"""AURORA on a third task, from Python: MuJoCo's Pusher (Gymnasium's ``Pusher-v5``).

Every episode starts with the arm posed so that its fingertip rests on the table 10 cm
beside the object (the pose comes from inverse kinematics, once: ``start_pose``). A
genotype is a controller around that pose: 14 genes in [-1, 1], the 7 joints' offsets from
it at the start of a 50-step episode and at its end (0.3 rad a unit, linearly
interpolated in between), tracked by a PD controller whose torques are clipped to the
action range [-2, 2]. Random controllers from a random pose in the joint ranges almost never
touch the object (none of 100 moved it 1 cm); from this pose most push it. The sensory
data is the object's (x, y) every 2 steps (25 steps of 2 channels), its final position the
ground truth (the grid's bounds: 15 cm around its start), and its fitness minus the
episode's control cost (Pusher-v5's own ``reward_ctrl``, −0.1·|a|² a step, summed: in
[−140, 0]). The search is ``incremental`` with the ``ae`` encoder (``--encoder``); every
genotype that ``ask()`` gives is simulated here and told back, with its fitness.
``--use-fitness`` lets the archive keep the cheaper of two close controllers; the fitness
is recorded either way (QD-score, grid mean fitness in the metrics rows).

    python python/examples/pusher.py --generations 20 --out pusher

draws the archive into ``pusher/pusher-archive.png`` (the object's final positions, its
start marked, coloured by the first latent coordinate with a colour key), prints what a
generation costs, split into simulation and search (ask, tell, training), and the share of
the archive's controllers that moved the object more than 1 cm.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

import aurora_qd

if TYPE_CHECKING:
    import gymnasium as gym
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

#: Float64 (and float32) numpy arrays.
Floats = npt.NDArray[np.float64]

EPISODE_STEPS = 50
RECORD_EVERY = 2
RECORDS = EPISODE_STEPS // RECORD_EVERY
#: The object's (x, y, z) in the observation of Pusher-v5.
OBJECT = slice(17, 20)
#: The fitness's bounds: Pusher-v5's control cost weighs |a|² by 0.1, and each of the 7
#: torques is at most 2 in magnitude, so a step costs at most 0.1·7·4 = 2.8.
FITNESS_BOUNDS = (-2.8 * EPISODE_STEPS, 0.0)
#: Where the fingertip starts, from the object's centre (m): on its +x side.
BESIDE = np.array([0.1, 0.0, 0.0])
#: Radians of joint offset per unit of gene, and the PD controller's gains.
SCALE, KP, KD = 0.3, 10.0, 1.0
#: Half the side of the ground truth's square around the object's start (m).
REACH = 0.15


def start_pose(env: "gym.Env[Any, Any]") -> Floats:
    """The 7 joint angles that put the fingertip (body ``tips_arm``) at the object's start
    plus ``BESIDE``: damped least squares from 20 fixed random poses, kept inside the joint
    ranges; the closest. Deterministic (its own seed)."""
    import mujoco

    u = cast("MujocoEnv", env.unwrapped)
    m, d = u.model, u.data
    obs, _ = env.reset(seed=0)
    target = obs[OBJECT] + BESIDE
    tip = m.body("tips_arm").id
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    qpos, jac = d.qpos.copy(), np.zeros((3, m.nv))
    rng = np.random.default_rng(0)

    def fingertip(q: Floats) -> Floats:
        d.qpos[:] = np.concatenate([q, qpos[7:]])
        mujoco.mj_forward(m, d)
        position: Floats = d.xpos[tip].copy()
        return position

    best: Floats | None = None
    best_error = np.inf
    for _ in range(20):
        q = rng.uniform(lo, hi)
        for _ in range(300):
            error = target - fingertip(q)
            mujoco.mj_jacBody(m, d, jac, None, tip)
            j = jac[:, :7]
            q = np.clip(q + 0.5 * j.T @ np.linalg.solve(j @ j.T + 1e-3 * np.eye(3), error), lo, hi)
        distance = float(np.linalg.norm(target - fingertip(q)))
        if distance < best_error:
            best, best_error = q, distance
    env.reset(seed=0)
    assert best is not None, "inverse kinematics found no finite pose"
    return best


def targets(start: Floats, genes: Floats) -> Floats:
    """The controller's joint targets, shape (50, 7): the start pose plus the genes' start
    and end offsets, interpolated."""
    w = np.linspace(0.0, 1.0, EPISODE_STEPS)[:, None]
    out: Floats = start + SCALE * ((1.0 - w) * genes[:7] + w * genes[7:])
    return out


def episode(env: "gym.Env[Any, Any]", start: Floats,
            genes: Floats) -> tuple[Floats, Floats, float, npt.NDArray[np.float32]]:
    """The object's path (25, 2), final position (2,), fitness (minus the control cost) and
    the torques applied (50, 7) under one controller. Every episode starts from the same
    state (reset seed 0, then the arm at ``start`` at rest), so a genotype's behaviour is a
    function of its genes."""
    u = cast("MujocoEnv", env.unwrapped)
    env.reset(seed=0)
    qpos = u.data.qpos.copy()
    qpos[:7] = start
    u.set_state(qpos, np.zeros(u.model.nv))
    lo, hi = u.model.jnt_range[:7, 0], u.model.jnt_range[:7, 1]
    path = np.empty((RECORDS, 2))
    applied = np.empty((EPISODE_STEPS, 7), dtype=np.float32)
    fitness = 0.0
    for t, target in enumerate(targets(start, genes)):
        q, qd = u.data.qpos[:7], u.data.qvel[:7]
        applied[t] = np.clip(KP * (np.clip(target, lo, hi) - q) - KD * qd, -2.0, 2.0)
        obs, _, _, _, info = env.step(applied[t])
        fitness += float(info["reward_ctrl"])
        if t % RECORD_EVERY == RECORD_EVERY - 1:
            path[t // RECORD_EVERY] = obs[OBJECT][:2]
    return path, path[-1], fitness, applied


def main(generations: int = 20, offspring: int = 200, initial_population: int = 200,
         seed: int = 1, out: "str | Path" = "pusher", quiet: bool = False,
         use_fitness: bool = False, variant: str = "incremental", encoder: str = "ae",
         draw_figure: bool = True) -> dict[str, Any]:
    """Runs the search and returns its figures: generations, archive size, the last metrics
    row, the share of the archive that moved the object more than 1 cm, and seconds spent
    simulating and searching."""
    import gymnasium as gym

    env = gym.make("Pusher-v5")
    start = start_pose(env)
    obs, _ = env.reset(seed=0)
    origin = obs[OBJECT][:2]
    (x, y) = (float(c) for c in origin)
    search = aurora_qd.Search(
        genotype_len=14, gene_bounds=(-1.0, 1.0), sensory_shape=(RECORDS, 2),
        ground_truth_bounds=((x - REACH, x + REACH), (y - REACH, y + REACH)),
        fitness_bounds=FITNESS_BOUNDS, use_fitness=use_fitness, variant=variant,
        encoder=encoder, generations=generations, offspring=offspring,
        initial_population=initial_population, seed=seed)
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
            sensory[i], truth[i], fitness[i], _ = episode(env, start, genes)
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
                      f"{row['offspring_evaluated']} episodes, grid coverage "
                      f"{row['grid_coverage']:.3f}, max fitness {row['max_fitness']:.2f}, "
                      f"QD-score {row['qd_score']:.0f}")
    moved = np.linalg.norm(search.data()["ground_truth"] - origin, axis=1) > 0.01
    report: dict[str, Any] = {
        "generations": generations,
        "archive": len(search),
        "metrics": last,
        "moved_share": float(moved.mean()),
        "episodes": episodes,
        "simulation_seconds": simulated,
        "search_seconds": searched,
        "seconds_per_episode": simulated / max(episodes, 1),
        "figure": None,
    }
    if draw_figure:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        report["figure"] = draw(search, origin, folder / "pusher-archive.png")
    if not quiet:
        print(f"{episodes} episodes: {simulated:.1f} s simulating "
              f"({1000 * report['seconds_per_episode']:.2f} ms each), {searched:.1f} s "
              f"searching (ask, tell and training); archive {len(search)}, "
              f"{100 * report['moved_share']:.0f} % of it moved the object more than 1 cm; "
              f"{report['figure']}")
    return report


def draw(search: "aurora_qd.Search", origin: Floats, path: Path) -> Path:
    """The archive's final object positions, coloured by their first latent coordinate
    (or the descriptor's first coordinate), with the object's start marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = search.data()
    fig, ax = plt.subplots(figsize=(6, 5))
    points = ax.scatter(data["ground_truth"][:, 0], data["ground_truth"][:, 1], s=6,
                        c=data["descriptor"][:, 0], cmap="viridis")
    fig.colorbar(points, label="descriptor 1 (latent 1 for a learned variant)")
    ax.scatter([origin[0]], [origin[1]], marker="x", s=80, c="red", label="object's start")
    ax.legend(loc="upper right")
    ax.set(xlabel="object final x (m)", ylabel="object final y (m)",
           title=f"Pusher-v5: {len(search)} controllers")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def compare(generations: int, seeds: int, encoder: str) -> list[tuple[int, float, float, float]]:
    """The learned descriptors' grid coverage against the ground truth's, per seed."""
    rows = []
    print(f"seed | handcoded grid coverage | incremental ({encoder}) grid coverage | ratio"
          " | moved > 1 cm (handcoded, incremental)")
    for seed in range(1, seeds + 1):
        hand, learned = (main(generations, seed=seed, quiet=True, variant=v, encoder=encoder,
                              draw_figure=False) for v in ("handcoded", "incremental"))
        h, lc = hand["metrics"]["grid_coverage"], learned["metrics"]["grid_coverage"]
        rows.append((seed, h, lc, lc / h))
        print(f"{seed} | {h:.3f} | {lc:.3f} | {lc / h:.2f} | "
              f"{hand['moved_share']:.2f}, {learned['moved_share']:.2f}")
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--offspring", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="pusher")
    parser.add_argument("--encoder", default="ae")
    parser.add_argument("--use-fitness", action="store_true",
                        help="let the archive keep the cheaper of two close controllers")
    parser.add_argument("--compare", type=int, metavar="SEEDS",
                        help="compare incremental's grid coverage with handcoded's over SEEDS")
    a = parser.parse_args()
    if a.compare:
        compare(a.generations, a.compare, a.encoder)
    else:
        main(a.generations, a.offspring, seed=a.seed, out=a.out, use_fitness=a.use_fitness,
             encoder=a.encoder)
