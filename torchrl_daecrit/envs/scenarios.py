"""Scenario generation: circle and square crossing, seeded test cases.

A :class:`Scenario` fixes the start and goal of every agent of one episode. It is
a pure function of its seed:

* **our generator** (``case_mode="ours"``): ``numpy.random.Generator`` seeded by a
  ``SeedSequence``; test case ``(seed, set, case)`` uses the entropy
  ``[seed, TEST_DOMAIN, set, case]`` and training episode ``e`` uses
  ``[seed, TRAIN_DOMAIN, e]``, so test and training streams never coincide;
* **CrowdNav's generator** (``case_mode="crowdnav"``): case ``i`` seeds numpy's
  legacy global generator with ``1000 + i`` and draws in CrowdNav's order
  (docs/crowdnav-equivalence.md), which reproduces CrowdNav's test cases exactly.

Rules (CrowdNav ``generate_circle_crossing_human`` / ``generate_square_crossing_human``):
the robot starts at (0, -4) with goal (0, 4); obstacles are placed one after the
other with rejection sampling against every earlier agent (robot included) with
the separation ``r_i + r_j + discomfort_dist``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ConfigError

__all__ = [
    "Scenario",
    "SCENARIOS",
    "CASE_MODES",
    "generate_scenario",
    "test_case",
    "training_case",
    "crowdnav_case",
    "TEST_DOMAIN",
    "TRAIN_DOMAIN",
]

SCENARIOS = ("circle_crossing", "square_crossing")
CASE_MODES = ("ours", "crowdnav")
TRAIN_DOMAIN = 0x7A11
TEST_DOMAIN = 0x7E57
#: Number of draws of the robot-free uniform stream kept for obstacle counts.
_RADIUS = 0.3
_V_PREF = 1.0
_DISCOMFORT = 0.2
#: Give up rejection sampling after this many tries (a full scene can have no room).
_MAX_TRIES = 100_000


@dataclass(frozen=True)
class Scenario:
    """Starts and goals of one episode (float64 numpy arrays).

    ``robot_pos``/``robot_goal`` are ``[K, 2]`` (learned robots; robot 0 is the
    paper's robot), ``obstacle_pos``/``obstacle_goal`` are ``[M, 2]`` (ORCA agents).
    """

    robot_pos: np.ndarray
    robot_goal: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_goal: np.ndarray

    @property
    def num_obstacles(self) -> int:
        return int(self.obstacle_pos.shape[0])

    @property
    def num_robots(self) -> int:
        return int(self.robot_pos.shape[0])


def _check_name(scenario: str) -> None:
    if scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")


def _place_agents(
    draw: Callable[[], float],
    scenario: str,
    count: int,
    circle_radius: float,
    square_width: float,
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Place ``count`` agents after the robot at (0, -r) -> (0, r), in CrowdNav's draw order."""
    starts = [(0.0, -circle_radius)]
    goals = [(0.0, circle_radius)]
    min_dist = _RADIUS + _RADIUS + _DISCOMFORT
    for _ in range(count):
        if scenario == "circle_crossing":
            for _try in range(_MAX_TRIES):
                angle = draw() * math.pi * 2
                nx = (draw() - 0.5) * _V_PREF
                ny = (draw() - 0.5) * _V_PREF
                px = circle_radius * math.cos(angle) + nx
                py = circle_radius * math.sin(angle) + ny
                if all(
                    math.hypot(px - sx, py - sy) >= min_dist and math.hypot(px - gx, py - gy) >= min_dist
                    for (sx, sy), (gx, gy) in zip(starts, goals)
                ):
                    break
            else:
                raise RuntimeError(f"could not place {count} agents in {scenario}")
            starts.append((px, py))
            goals.append((-px, -py))
        else:  # square_crossing
            sign = -1.0 if draw() > 0.5 else 1.0
            for _try in range(_MAX_TRIES):
                px = draw() * square_width * 0.5 * sign
                py = (draw() - 0.5) * square_width
                if all(math.hypot(px - sx, py - sy) >= min_dist for sx, sy in starts):
                    break
            else:
                raise RuntimeError(f"could not place {count} agents in {scenario}")
            for _try in range(_MAX_TRIES):
                gx = draw() * square_width * 0.5 * -sign
                gy = (draw() - 0.5) * square_width
                if all(math.hypot(gx - ox, gy - oy) >= min_dist for ox, oy in goals):
                    break
            else:
                raise RuntimeError(f"could not place {count} goals in {scenario}")
            starts.append((px, py))
            goals.append((gx, gy))
    return starts, goals


def generate_scenario(
    draw: Callable[[], float],
    num_obstacles: int,
    num_robots: int = 1,
    scenario: str = "circle_crossing",
    circle_radius: float = 4.0,
    square_width: float = 10.0,
) -> Scenario:
    """Build a scenario from a stream of U[0, 1) draws.

    Robots 1..K-1 (multi-robot mode) are placed first, by the same rule as the
    obstacles, then the ``num_obstacles`` ORCA obstacles.
    """
    _check_name(scenario)
    starts, goals = _place_agents(draw, scenario, num_robots - 1 + num_obstacles, circle_radius, square_width)
    s = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    return Scenario(s[:num_robots], g[:num_robots], s[num_robots:], g[num_robots:])


def _seeded_case(entropy: list[int], obstacles: tuple[int, int], num_robots: int, scenario: str) -> Scenario:
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    lo, hi = obstacles
    count = int(rng.integers(lo, hi + 1))
    return generate_scenario(rng.random, count, num_robots, scenario)


def test_case(
    seed: int,
    set_index: int,
    case_index: int,
    obstacles: tuple[int, int] = (1, 10),
    num_robots: int = 1,
    scenario: str = "circle_crossing",
) -> Scenario:
    """Test case ``(seed, set, case)`` of our generator: a pure function of its arguments.

    The obstacle count is uniform in ``obstacles`` (inclusive), drawn first.
    """
    return _seeded_case([int(seed), TEST_DOMAIN, int(set_index), int(case_index)], obstacles, num_robots, scenario)


test_case.__test__ = False  # not a pytest test


def training_case(
    seed: int, episode: int, obstacles: tuple[int, int] = (1, 10), num_robots: int = 1, scenario: str = "circle_crossing"
) -> Scenario:
    """Training episode ``episode`` of the stream ``seed`` (disjoint from every test case)."""
    return _seeded_case([int(seed), TRAIN_DOMAIN, int(episode)], obstacles, num_robots, scenario)


def crowdnav_case(
    case_index: int, num_obstacles: int = 5, num_robots: int = 1, scenario: str = "circle_crossing"
) -> Scenario:
    """CrowdNav's test case ``case_index``: legacy numpy seed ``1000 + case_index``.

    Uses a private ``RandomState`` (the same stream as ``np.random.seed``) so the
    global numpy state is left alone.
    """
    rs = np.random.RandomState(1000 + int(case_index))
    return generate_scenario(rs.random_sample, num_obstacles, num_robots, scenario)
