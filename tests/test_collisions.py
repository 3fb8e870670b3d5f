"""Collision diagnosis: the classification of a hand-made trace, and a real replay that
must agree with the evaluation's own outcomes."""

import jax
import numpy as np

from jaxlc.analysis.collisions import Trace, classify, trace_baseline
from jaxlc.demos.expert import ExpertParams
from jaxlc.evaluation.policies import always_right_policy
from jaxlc.evaluation.rollout import episode_outcomes


def _trace(changing, collision, dx, traffic_changing=None, expert_go=None, expert_fails=None):
    changing = np.asarray(changing, bool)[None]  # (1, T, E)
    collision = np.asarray(collision, bool)[None]
    live = ~np.concatenate([np.zeros_like(collision[:, :1]), np.cumsum(collision, axis=1)[:, :-1] > 0], axis=1)
    dx = np.asarray(dx, np.float32)[None]  # (1, T, E, N)
    tc = np.zeros(dx.shape, bool) if traffic_changing is None else np.asarray(traffic_changing, bool)[None]
    go = np.ones(changing.shape, bool) if expert_go is None else np.asarray(expert_go, bool)[None]
    fails = np.zeros(changing.shape + (6,), bool) if expert_fails is None else np.asarray(expert_fails, bool)[None]
    return Trace(
        live=live,
        collision=collision,
        ego_changing=changing,
        dx=dx,
        dy=np.full(dx.shape, 2.0, np.float32),
        traffic_changing=tc,
        expert_go=go,
        expert_fails=fails,
    )


def test_classify_a_handmade_trace():
    # Episode 0: a change begun at decision 1 that collides at decision 3 with the car
    # behind (dx -3). Episode 1: keeps its lane 2 decisions, then a change that finishes
    # safely. Episode 2: a change begun at decision 2, collides at decision 4 while the car
    # ahead (dx +2) changes lanes too, as it already did when the ego's change began. The
    # expert would have refused episode 2's change (and nothing else of the three).
    T, E = 6, 3
    changing = np.zeros((T, E), bool)
    changing[0:4, 0] = True
    changing[2:5, 1] = True
    changing[1:5, 2] = True
    collision = np.zeros((T, E), bool)
    collision[3, 0] = True
    collision[4, 2] = True
    dx = np.full((T, E, 2), 50.0)
    dx[3, 0, 1] = -3.0
    dx[4, 2, 0] = 2.0
    tc = np.zeros((T, E, 2), bool)
    tc[0:5, 2, 0] = True  # ... and was already when episode 2's change was decided (record 0)
    go = np.ones((T, E), bool)
    go[1, 2] = False
    go[3, 1] = False  # not where episode 1's change began: no effect
    fails = np.zeros((T, E, 6), bool)
    fails[1, 2, [1, 5]] = True  # episode 2's refused change: front gap over the change, rear TTC
    fails[3, 1, 0] = True  # not a change start: not counted
    r = classify(_trace(changing, collision, dx, tc, go, fails))
    assert r["episodes"] == 3 and r["collisions"] == 2
    assert r["kinds"] == {
        "during own lane change": 2,
        "hit a vehicle ahead": 1,
        "hit by / into a vehicle behind": 1,
        "other vehicle changing lanes": 1,
        "other vehicle already changing lanes when the ego began": 1,
    }
    assert r["changes_begun_at_first_decision"] == {"changes": 1, "collisions": 1, "collision_rate": 1.0}
    assert r["changes_begun_later"] == {"changes": 2, "collisions": 1, "collision_rate": 0.5}
    assert r["fatal_change_start_decisions"] == [0, 1]
    assert r["changes_the_expert_would_refuse"] == {"changes": 1, "collisions": 1, "collision_rate": 1.0}
    assert r["changes_the_expert_would_begin"] == {"changes": 2, "collisions": 1, "collision_rate": 0.5}
    by = r["refused_changes_by_failed_check"]
    assert {c: v["changes"] for c, v in by.items() if v["changes"]} == {"front gap over the change": 1, "rear TTC": 1}
    assert by["rear TTC"]["collisions"] == 1 and by["front gap"] == {"changes": 0, "collisions": 0}


def test_replay_agrees_with_the_evaluation(env, params):
    """Always turning right from decision 1: the traced collisions are exactly the
    evaluation's, each one during the ego's own change, and every episode began one."""
    key = jax.random.key(11)
    steps = int(params.max_steps)
    trace = trace_baseline(env, params, "right", key[None], 64, steps, ExpertParams.default())
    outcomes = jax.jit(lambda k: episode_outcomes(env, always_right_policy, k, params, 64))(key)
    np.testing.assert_array_equal(np.asarray(trace.collision[0]).any(0), np.asarray(outcomes.collision))
    r = classify(trace)
    assert r["collisions"] == int(np.asarray(outcomes.collision).sum()) > 0
    assert r["kinds"]["during own lane change"] == r["collisions"]
    assert r["changes_begun_at_first_decision"]["changes"] == 64
    assert len(r["fatal_change_start_decisions"]) == r["collisions"]
    # The careless driver begins where the expert would not, and that is where it collides.
    refused, begun = r["changes_the_expert_would_refuse"], r["changes_the_expert_would_begin"]
    changes = r["changes_begun_at_first_decision"]["changes"] + r["changes_begun_later"]["changes"]
    assert refused["changes"] + begun["changes"] == changes and refused["changes"] > 0
    assert refused["collision_rate"] > begun["collision_rate"]
    # Every refused change failed at least one check; an accepted one none (the expert
    # begins a change where it may and no check fails).
    t = jax.tree.map(np.asarray, trace)
    before = np.concatenate([np.zeros_like(t.ego_changing[:, :1]), t.ego_changing[:, :-1]], axis=1)
    starts = t.live & t.ego_changing & ~before
    assert t.expert_fails[starts & ~t.expert_go].any(-1).all()
    assert not t.expert_fails[starts & t.expert_go].any()
    by = r["refused_changes_by_failed_check"]
    assert max(v["changes"] for v in by.values()) <= refused["changes"] <= sum(v["changes"] for v in by.values())
