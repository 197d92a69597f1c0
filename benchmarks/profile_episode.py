"""Where an episode's time goes: the agent on one benchmark episode, under cProfile.

    python benchmarks/profile_episode.py scenarios/table2_16to20_clutter_selective.yaml \
        [--episode 1] [--budget 12] [--top 20] [--no-sleeping] [--scene-graph accessibility]

Runs the learned agent on episode `--episode` of the scenario with the step budget set to
`--budget` executed actions (failed plans are capped at three per budgeted action, as in the
benchmark; the scenario's own `step_budget` replays the benchmark's episode), then prints the
wall and simulated time, the episode's outcome, one line per logged step (kind,
executed, simulated seconds, wall seconds, the reason) and the `--top` functions by time
spent in themselves. The decisions are deterministic, so two commits run on the same episode
make the same choices until their code makes them differ. `--no-sleeping` simulates every
object at every step (`world.physics.sleeping: false`), for comparing what sleeping saves.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import io
import pstats
import sys
import time


def main(argv=None) -> int:
    from tamp_rearr.config import load_scenario
    from tamp_rearr.policy.agent import SelectiveRearrangementAgent
    from tamp_rearr.sim.env import SimEnv

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--budget", type=int, default=12, help="executed actions (the episode's step budget)")
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument("--no-sleeping", action="store_true", help="simulate every object at every step")
    ap.add_argument("--scene-graph", choices=("none", "position", "accessibility"),
                    help="the sequencing's scene graph (Table 3's cells; default: the scenario's)")
    args = ap.parse_args(argv)

    scenario = dataclasses.replace(load_scenario(args.scenario), step_budget=args.budget)
    if args.scene_graph:
        scenario = dataclasses.replace(scenario, sequencing=dataclasses.replace(scenario.sequencing,
                                                                                scene_graph=args.scene_graph))
    if args.no_sleeping:
        world = scenario.world
        scenario = dataclasses.replace(scenario, world=dataclasses.replace(
            world, physics=dataclasses.replace(world.physics, sleeping=False)))
    agent = SelectiveRearrangementAgent(scenario)
    env = SimEnv(scenario)
    env.reset(args.episode)
    profile = cProfile.Profile()
    start = time.perf_counter()
    profile.enable()
    agent.run(env)
    profile.disable()
    wall = time.perf_counter() - start
    sim = sum(s.sim_time for s in env.log)
    executed = sum(1 for s in env.log if s.executed)
    print(f"{scenario.name} episode {args.episode}: wall {wall:.1f} s, simulated {sim:.1f} s, "
          f"{len(env.log)} steps logged, {executed} executed; agent: {agent.stop_reason}")
    result = env.result()
    error = "-" if result.position_error is None else f"{result.position_error * 100:.2f} cm"
    print(f"completed {result.completed}, position error {error}, planning steps {result.planning_steps}")
    for o in result.objects:
        if (o.target and not o.placed) or (not o.target and not o.in_bin):
            where = "in the bin" if o.in_bin else "on the table"
            print(f"  missed: {'target' if o.target else 'non-target'} {o.name}, {where}"
                  + (f", {o.position_error * 100:.1f} cm from its goal" if o.target and o.position_error is not None else ""))
    print("| step | action | executed | sim s | wall s | reason |\n|---|---|---|---|---|---|")
    for s in env.log:
        print(f"| {s.step} | {s.action['kind']} | {s.executed} | {s.sim_time:.1f} | {s.wall_time:.1f} | "
              f"{s.reason[:70]} |")
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(args.top)
    print(text.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
