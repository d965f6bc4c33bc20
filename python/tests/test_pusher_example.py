"""examples/pusher.py: AURORA with an lstm encoder on Gymnasium's MuJoCo Pusher-v5, on a
short budget. CI installs the `examples` extra (gymnasium[mujoco], matplotlib); without it
the test is skipped and says why."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("gymnasium", reason="the examples extra (gymnasium[mujoco]) is not installed")
pytest.importorskip("matplotlib", reason="the examples extra (matplotlib) is not installed")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pusher.py"


def test_the_pusher_example_searches_and_draws_its_archive(tmp_path):
    spec = importlib.util.spec_from_file_location("pusher", EXAMPLE)
    pusher = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pusher)
    report = pusher.main(generations=4, offspring=30, initial_population=30, out=tmp_path,
                         quiet=True, use_fitness=True)
    assert report["generations"] == 4 and report["archive"] > 0
    # The fitness (minus the control cost) is told and recorded, inside its bounds.
    low, high = pusher.FITNESS_BOUNDS
    assert low <= report["metrics"]["max_fitness"] < high
    assert report["metrics"]["qd_score"] > 0
    # 30 initial episodes, then the mutated ones of each generation.
    assert 30 < report["episodes"] <= 30 + 4 * 30
    assert report["simulation_seconds"] > 0 and report["search_seconds"] > 0
    figure = Path(report["figure"])
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The controller's torques are the genes' interpolation, inside the action range.
    import numpy as np

    genes = np.linspace(-1, 1, 14)
    a = pusher.actions(genes)
    assert a.shape == (50, 7)
    np.testing.assert_allclose(a[0], 2 * genes[:7], rtol=1e-6)
    np.testing.assert_allclose(a[-1], 2 * genes[7:], rtol=1e-6)
    # The fitness is minus Pusher-v5's control cost, 0.1·|a|² a step, summed.
    import gymnasium as gym

    _, _, fitness = pusher.episode(gym.make("Pusher-v5"), genes)
    np.testing.assert_allclose(fitness, -0.1 * (a.astype(np.float64) ** 2).sum(), rtol=1e-5)
