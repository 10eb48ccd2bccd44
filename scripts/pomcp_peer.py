#!/usr/bin/env python3
"""POMCP peer of `glance bench closed-loop` (the `pomcp` policies).

A long-running process: one JSON request per line on stdin, one JSON reply
per line on stdout, until stdin closes.

    python3 scripts/pomcp_peer.py

Request (the decision problem as `glance_planner::pomdp::PomdpModel` exports
it, from the same fused map, tables and costs the branch and bound plans
with; times in seconds, lengths in metres):

    {"model": {
        "robot_width": W, "observation_time": t_obs, "looks_left": M,
        "features": [[w_0, w_1, ...], ...],          # hypothesis weights per feature
        "gaps": [{"features": [fa, fb],
                  "width": [[[mean, var], ...], ...]}],  # width under (ha, hb)
        "start": {"through": [per gap], "detour": d},     # terminal costs from here
        "looks": [{"gap": g,                           # look at gap g from a viewpoint
                   "obs_var": [[var, ...], ...],       # measurement variance under (ha, hb)
                   "through": [per gap], "detour": d,  # terminal costs from there
                   "motion": [from here, from look 0, from look 1, ...]}]},
     "budget_s": 0.015, "seed": 7, "particles": 1000}

Reply: {"action": "look" | "through" | "detour", "index": i, "sims": n, "ms": t,
"expected": c} (`index`: the look or the gap; `expected`: minus the root's value of
the chosen action, the expected cost in s, or null), or {"error": "..."}.

The generative model (docs/closed-loop.md, "POMCP"):
  * state: a hypothesis per feature (drawn with the mixture's weights) and a
    true width per gap, `N(mean, var)` of its two edges' hypotheses, with the
    robot's place (here or a look), the looks left and whether it is done;
  * look i: cost = its motion from the robot's place + t_obs; it measures its
    gap's width, z = width + N(0, obs_var[ha][hb]); the observation is z in
    bins of 0.02 m about W (clipped to +-0.16 m), so histories can repeat;
  * go through gap g: its cost from the robot's place when width >= W, else
    a failure: that cost plus the detour from there (drive in, back, detour);
  * the detour: its cost from the robot's place. Reward = -cost, no discount.
  * rollout: from the robot's place, the cheaper of the detour and the gap
    with the lowest expected cost under the prior (failures priced as above),
    one step; the tree holds everything else.

POMCP (pomdp_py.POMCP) with `planning_time = budget_s`, max depth
`looks_left + 1`, exploration constant = the detour's cost from here (the
scale of the returns), a fresh particle belief from the model's prior at
every decision (the caller re-exports the model after every real look).
"""

import json
import math
import random
import sys
import time

import pomdp_py

BIN = 0.02
BINS = 8


class State(pomdp_py.State):

    def __init__(self, place, left, done, hyp, widths):
        self.place = place  # -1: here, else a look index
        self.left = left
        self.done = done
        self.hyp = hyp
        self.widths = widths

    def __hash__(self):
        return hash((self.place, self.left, self.done, self.hyp, self.widths))

    def __eq__(self, other):
        return (
            isinstance(other, State)
            and self.place == other.place
            and self.left == other.left
            and self.done == other.done
            and self.hyp == other.hyp
            and self.widths == other.widths
        )


class Action(pomdp_py.Action):

    def __init__(self, kind, index=0):
        self.kind = kind
        self.index = index

    def __hash__(self):
        return hash((self.kind, self.index))

    def __eq__(self, other):
        return isinstance(other, Action) and (self.kind, self.index) == (other.kind, other.index)

    def __repr__(self):
        return f"{self.kind}({self.index})"


class Obs(pomdp_py.Observation):

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return hash(self.value)

    def __eq__(self, other):
        return isinstance(other, Obs) and self.value == other.value


NOOP = Action("noop")


class Problem:
    def __init__(self, m, rng):
        self.m = m
        self.rng = rng
        self.w = m["robot_width"]
        self.t_obs = m["observation_time"]
        self.looks = m["looks"]
        self.gaps = m["gaps"]
        self.n_g = len(self.gaps)
        self.terminals = [Action("detour")] + [Action("through", g) for g in range(self.n_g)]
        self.look_actions = [Action("look", i) for i in range(len(self.looks))]
        # P(passable) per gap under the prior, for the rollout.
        self.p_pass = []
        fw = m["features"]
        for gap in self.gaps:
            fa, fb = gap["features"]
            p = 0.0
            for ha, wa in enumerate(fw[fa]):
                for hb, wb in enumerate(fw[fb]):
                    mean, var = gap["width"][ha][hb]
                    s = math.sqrt(max(var, 1e-12))
                    p += wa * wb * 0.5 * (1.0 + math.erf((mean - self.w) / (s * math.sqrt(2.0))))
            self.p_pass.append(min(max(p, 0.0), 1.0))

    def costs_at(self, place):
        return self.m["start"] if place < 0 else self.looks[place]

    def sample_state(self):
        fw = self.m["features"]
        hyp = tuple(self.rng.choices(range(len(w)), weights=w)[0] for w in fw)
        widths = []
        for gap in self.gaps:
            fa, fb = gap["features"]
            mean, var = gap["width"][hyp[fa]][hyp[fb]]
            widths.append(self.rng.gauss(mean, math.sqrt(max(var, 0.0))))
        return State(-1, self.m["looks_left"], False, hyp, tuple(widths))

    def step_cost(self, s, a):
        c = self.costs_at(s.place)
        if a.kind == "detour":
            return c["detour"]
        if a.kind == "through":
            cost = c["through"][a.index]
            if s.widths[a.index] < self.w:
                cost += c["detour"]
            return cost
        if a.kind == "look":
            return self.looks[a.index]["motion"][s.place + 1] + self.t_obs
        return 0.0

    def rollout_action(self, s):
        c = self.costs_at(s.place)
        best, pick = c["detour"], self.terminals[0]
        for g in range(self.n_g):
            e = c["through"][g] + (1.0 - self.p_pass[g]) * c["detour"]
            if e < best:
                best, pick = e, self.terminals[g + 1]
        return pick


class Transition(pomdp_py.TransitionModel):
    def __init__(self, pb):
        self.pb = pb

    def sample(self, state, action):
        if state.done or action.kind == "noop":
            return state
        if action.kind == "look":
            return State(action.index, state.left - 1, False, state.hyp, state.widths)
        return State(state.place, state.left, True, state.hyp, state.widths)


class Observation(pomdp_py.ObservationModel):
    def __init__(self, pb):
        self.pb = pb

    def sample(self, next_state, action):
        if action.kind != "look":
            return Obs(None)
        look = self.pb.looks[action.index]
        g = look["gap"]
        fa, fb = self.pb.gaps[g]["features"]
        var = look["obs_var"][next_state.hyp[fa]][next_state.hyp[fb]]
        z = next_state.widths[g] + self.pb.rng.gauss(0.0, math.sqrt(max(var, 0.0)))
        b = max(-BINS, min(BINS, round((z - self.pb.w) / BIN)))
        return Obs((action.index, b))


class Reward(pomdp_py.RewardModel):
    def __init__(self, pb):
        self.pb = pb

    def sample(self, state, action, next_state):
        if state.done:
            return 0.0
        return -self.pb.step_cost(state, action)


class Policy(pomdp_py.RolloutPolicy):
    def __init__(self, pb):
        self.pb = pb

    def get_all_actions(self, state=None, history=None):
        if state is None:
            return self.pb.terminals + self.pb.look_actions
        if state.done:
            return [NOOP]
        if state.left <= 0:
            return self.pb.terminals
        return self.pb.terminals + self.pb.look_actions

    def sample(self, state):
        return self.pb.rng.choice(self.get_all_actions(state))

    def rollout(self, state, history=None):
        if state.done:
            return NOOP
        return self.pb.rollout_action(state)


def decide(req):
    rng = random.Random(int(req.get("seed", 0)))
    pb = Problem(req["model"], rng)
    n = int(req.get("particles", 1000))
    belief = pomdp_py.Particles([pb.sample_state() for _ in range(n)])
    policy = Policy(pb)
    agent = pomdp_py.Agent(belief, policy, Transition(pb), Observation(pb), Reward(pb))
    scale = max(1.0, pb.m["start"]["detour"])
    planner = pomdp_py.POMCP(
        max_depth=int(pb.m["looks_left"]) + 1,
        discount_factor=1.0,
        planning_time=max(1e-4, float(req["budget_s"])),
        num_sims=-1,
        exploration_const=scale,
        rollout_policy=policy,
        show_progress=False,
    )
    t0 = time.perf_counter()
    a = planner.plan(agent)
    ms = (time.perf_counter() - t0) * 1e3
    sims = getattr(planner, "last_num_sims", -1)
    try:
        value = agent.tree[a].value
    except Exception:  # no statistics for the action
        value = None
    expected = -value if value is not None and math.isfinite(value) else None
    return {"action": a.kind, "index": a.index, "sims": sims, "ms": ms, "expected": expected}


def main():
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            reply = decide(json.loads(line))
        except Exception as e:  # the caller reports it with the world's seed
            reply = {"error": f"{type(e).__name__}: {e}"}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
