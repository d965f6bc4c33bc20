"""The ballistic task of spec section 1 in pure Python, in the spec's order of operations:
the same floats as aurora's own (``tests/test_aurora_qd.py`` checks that ask/tell with it
reproduces ``aurora run``'s archive byte for byte). A model for bringing your own simulator.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
import numpy.typing as npt

GRAVITY, MAX_FORCE, RESTITUTION, STEPS = 9.81, 200.0, 0.6, 50


def ballistic(genes: Sequence[float], offset: float,
              scale: float) -> Optional[tuple[list[list[float]], list[float]]]:
    """Spec section 1 in its order of operations: (sensory (50, 2), ground truth) or None."""
    p0 = offset + scale * genes[0]
    p1 = offset + scale * genes[1]
    angle, force = p0 * (math.pi / 2), p1 * MAX_FORCE
    if force * math.sin(angle) <= 3.0 * GRAVITY:
        return None
    s, c = math.sin(angle), math.cos(angle)
    a = [force * c, force * s - GRAVITY]
    v, p = [0.0, 0.0], [0.0, 0.0]
    path = [[0.0, 0.0]]
    for _ in range(STEPS - 1):
        v[0] += a[0]
        v[1] += a[1]
        p[0] += v[0]
        p[1] += v[1]
        a = [0.0, -GRAVITY]
        if p[1] <= 0.0:
            p[1] = 0.0
            a[1] = -RESTITUTION * v[1]
            v[1] = 0.0
        path.append(list(p))
    vx, vy = force * c, force * s - GRAVITY
    px, py = vx / 2.0, vy / 2.0
    tmax = force * s / GRAVITY - 1.0
    truth = [(vx * tmax + px) / 1000.0 - 1.0,
             (-GRAVITY * 0.5 * tmax * tmax + vy * tmax + py) / 1000.0 - 1.0]
    return path, truth


def evaluate(genotypes: npt.NDArray[np.float64], offset: float, scale: float
             ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Every genotype's (sensory, ground truth, alive), as ``Search.tell`` takes them."""
    n = len(genotypes)
    sensory, truth, alive = np.zeros((n, STEPS, 2)), np.zeros((n, 2)), np.zeros(n, bool)
    for i, g in enumerate(genotypes):
        e = ballistic(g, offset, scale)
        if e is not None:
            sensory[i], truth[i], alive[i] = e[0], e[1], True
    return sensory, truth, alive
