"""What one ask/tell round trip from Python costs against ``step()`` in Rust, for the
ballistic task's 200 offspring per generation (``handcoded`` variant, thesis preset).

    python python/examples/overhead.py

Both searches run the same generations: the ask/tell loop evaluates with the pure-Python
ballistic task of ``ballistic.py`` (the same floats as Rust's), so both archives stay
identical. ``step()`` asks, evaluates in Rust and tells without leaving Rust; for the
ask/tell loop only ``ask()`` and ``tell()`` are timed (the genotypes cross as one numpy
array, the 50 × 2 sensory values, ground truths and alive mask as three), not the Python
simulation between them.
"""

import time

import aurora_qd
from ballistic import evaluate

GENERATIONS = 300


def main() -> None:
    stepped = aurora_qd.Search(task="ballistic", variant="handcoded", threads=1)
    while stepped.step() is None:  # the initial population, then generation 0
        pass
    t = time.perf_counter()
    for _ in range(GENERATIONS):
        stepped.step()
    step_s = (time.perf_counter() - t) / GENERATIONS

    told = aurora_qd.Search(task="ballistic", variant="handcoded", threads=1)
    crossing = 0.0
    while told.generation <= GENERATIONS:
        t0 = time.perf_counter()
        genotypes = told.ask()
        t1 = time.perf_counter()
        sensory, truth, alive = evaluate(genotypes, 0.0, 1.0)
        t2 = time.perf_counter()
        row = told.tell(sensory, ground_truth=truth, alive=alive)
        t3 = time.perf_counter()
        if row is not None and row["generation"] > 0:
            crossing += (t1 - t0) + (t3 - t2)
    tell_s = crossing / GENERATIONS
    assert told.archive_csv() == stepped.archive_csv()
    print(f"step() in Rust: {1e3 * step_s:.3f} ms per generation; ask + tell from Python: "
          f"{1e3 * tell_s:.3f} ms per generation ({tell_s / step_s:.2f}x), "
          f"{GENERATIONS} generations each")


if __name__ == "__main__":
    main()
