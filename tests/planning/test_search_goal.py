"""J2's goal term: closeness to the goal centre (default) vs the probability of being inside."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.errors import BadInput
from groundstation.planning.rrt import Tree
from groundstation.planning.search import GoalRegion, Weights, goal_closeness, goal_probability, search
from groundstation.scenario import parse_scenario, resolve_scenario


def _tree(finals):
    """Root at the origin and one child per final state (all particles there), equal costs."""
    t = Tree(1 + len(finals), 4)
    t.add(1, state=np.zeros((1, 3)), particles=np.zeros((1, 4, 3)), weights=np.full((1, 4), 0.25))
    k = len(finals)
    st = np.array([[x, y, 0.0] for x, y in finals])
    t.add(k, state=st, parent=np.zeros(k, int), depth=np.ones(k, int), time=np.ones(k),
          particles=np.repeat(st[:, None, :], 4, axis=1), weights=np.full((k, 4), 0.25))
    return t


def test_closeness_prefers_the_centre_where_inside_is_indifferent():
    t = _tree([(1.25, 0.0), (1.02, 0.0)])          # rim (0.25 of 0.30 m) and near the centre
    nodes = np.array([1, 2])
    inside = GoalRegion((1.0, 0.0), 0.30, term="inside")
    close = GoalRegion((1.0, 0.0), 0.30)
    assert np.allclose(goal_probability(t, nodes, inside), [1.0, 1.0])
    c = goal_closeness(t, nodes, close)
    assert c[1] > 0.99 and c[0] == pytest.approx(1 - (0.25 / 0.30) ** 2, rel=1e-5)
    w = Weights(time=0.0, accuracy=1.0, safety=0.0)
    assert search(t, close, w).node == 2
    assert search(t, inside, w).accuracy == pytest.approx(0.0)       # both nodes score the same


def test_particles_outside_count_zero():
    t = _tree([(1.0, 0.0)])
    t.particles[1, :2, 0] = 2.0                      # half the particles far away
    assert goal_closeness(t, np.array([1]), GoalRegion((1.0, 0.0), 0.3))[0] == pytest.approx(0.5)


def _fig39_with(line: str) -> str:
    """The shipped default scenario's text with `line` added to its [planner] table."""
    text = resolve_scenario("paper_fig3_9").read_text()
    return text.replace("[planner]\n", "[planner]\n" + line, 1)


def test_scenario_goal_term_key():
    assert parse_scenario(_fig39_with('goal_term = "inside"\n')).planner.goal_term == "inside"
    assert parse_scenario(_fig39_with("")).planner.goal_term == "closeness"
    with pytest.raises(BadInput, match="goal_term"):
        parse_scenario(_fig39_with('goal_term = "nearest"\n'))
