"""Placing long objects held by an end: set down (the default) against let go from where the
object clears the table (the placement before the set-down).

    python benchmarks/bench_set_down.py [--trials 5] [--objects banana,phillips_screwdriver,...]

A long object whose middle the hand cannot reach between neighbours is taken by one of the
heuristic's end grasps (`heuristic_actions.end_grasps`, the grasps the agent falls back on),
and pivots in the jaw. Each trial draws (seeded) the object's pose, a goal spot with its yaw,
and two neighbours standing beside the goal spot (a pudding box within 2 cm of the object's
footprint there, a plum within 4 cm: an end-grasped banana fell onto its back across such a
box in a benchmark episode). The object
is grasped by its first end grasp; the world is kept as it stands then and the placement is
made twice from there: set down, and let go from the clearance height. Printed per object and
way: trials, how many of the placed objects toppled (more than 45 degrees from their resting
tilt), how many lie within 5 cm of where the placement meant them (the paper's tolerance), the
mean distance, and how many neighbours were knocked (moved over 1 cm or tilted over 10 degrees).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

DEFAULT_OBJECTS = "banana,phillips_screwdriver,flat_screwdriver,large_marker"
NEIGHBOURS = ("pudding_box", "plum")
# m at most between a neighbour and the object's footprint at its goal (the banana's goal was
# 1-2 cm from the pudding box's side)
NEIGHBOUR_GAP = {"pudding_box": 0.02, "plum": 0.04}
OBJECT_AT, GOAL_AT = (0.47, -0.13), (0.44, 0.10)  # m, each trial jitters them by up to 3 cm
TOPPLED, KNOCKED_MOVE, KNOCKED_TILT = np.radians(45), 0.01, np.radians(10)


def draw_trial(rng, name: str, models) -> dict:
    """One trial's poses: the object, the goal spot and yaw, and the neighbours, each standing
    within NEIGHBOUR_GAP of the object's footprint at its goal, clear of it, of the object where
    it lies, and of each other."""
    from tamp_rearr.sim.footprint import overlap, place
    from tamp_rearr.types import PlanarPose

    fp = np.asarray(models[name].footprint)
    for _ in range(1000):
        obj = PlanarPose(*(np.add(OBJECT_AT, rng.uniform(-0.03, 0.03, 2))), 0.0, float(rng.uniform(-np.pi, np.pi)))
        goal = PlanarPose(*(np.add(GOAL_AT, rng.uniform(-0.03, 0.03, 2))), 0.0, float(rng.uniform(-np.pi, np.pi)))
        at_goal = place(fp, goal.x, goal.y, goal.yaw)
        poses, shapes = {}, [at_goal, place(fp, obj.x, obj.y, obj.yaw)]
        for n in NEIGHBOURS:
            for _ in range(200):
                r, a = rng.uniform(0.03, 0.15), rng.uniform(-np.pi, np.pi)
                pose = PlanarPose(goal.x + r * np.cos(a), goal.y + r * np.sin(a), 0.0, float(rng.uniform(-np.pi, np.pi)))
                shape = place(np.asarray(models[n].footprint), pose.x, pose.y, pose.yaw)
                if not any(overlap(shape, other) for other in shapes) and overlap(shape, at_goal, NEIGHBOUR_GAP[n]):
                    poses[n] = pose
                    shapes.append(shape)
                    break
        if len(poses) == len(NEIGHBOURS):
            return {"object": obj, "goal": goal, "neighbours": poses}
    raise RuntimeError(f"no neighbours fit beside {name}'s goal in 1000 draws")


def end_grasp(world, name: str, grid):
    """The object's first end grasp, as the agent's heuristic lays it out from the camera's
    heightmap (`heuristic_actions.end_grasps`)."""
    from tamp_rearr.perception.heightmap import make_heightmap
    from tamp_rearr.perception.segmentation import make_segmenter
    from tamp_rearr.policy.heuristic_actions import end_grasps

    hm = make_heightmap(world.render(), grid)
    p = world.planar_pose(name)
    seg = min(make_segmenter("depth").segment(hm), key=lambda s: np.hypot(s.world_xy[0] - p.x, s.world_xy[1] - p.y))
    ends = end_grasps(hm, seg)
    return ends[0] if ends else None


def main(argv=None) -> int:
    from tamp_rearr.assets.builtin_objects import builtin_library
    from tamp_rearr.config import MotionConfig, WorldConfig
    from tamp_rearr.motion.primitives import PandaPrimitives
    from tamp_rearr.perception.heightmap import HeightmapGrid
    from tamp_rearr.sim.world import World

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5, help="per object")
    parser.add_argument("--objects", default=DEFAULT_OBJECTS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    lib = builtin_library()
    names = args.objects.split(",")
    unknown = [n for n in names + list(NEIGHBOURS) if n not in lib]
    if unknown:
        raise SystemExit(f"--objects: no built-in object {unknown}; there are {sorted(lib)}")
    models = {n: lib[n] for n in names + list(NEIGHBOURS)}
    cfg = WorldConfig()
    world = World(cfg, list(models.values()))
    robot = PandaPrimitives(world, models, cfg, MotionConfig())
    grid = HeightmapGrid.for_world(cfg)
    rng = np.random.default_rng(args.seed)
    rows = {}
    start = time.perf_counter()
    for name in names:
        for trial in range(args.trials):
            t = draw_trial(rng, name, models)
            world.reset()
            robot.held = None
            world.set_pose(name, t["object"])
            for n, pose in t["neighbours"].items():
                world.set_pose(n, pose)
            world.advance(0.3)
            rest_tilt = world.tilt(name)
            g = end_grasp(world, name, grid)
            out = robot.grasp(g.x, g.y, g.z, g.theta) if g is not None else None
            if out is None or out.held != name:
                print(f"{name} trial {trial}: {'no end grasp' if g is None else out.reason}; skipped", flush=True)
                continue
            # Where the placement means it to lie: as it lay in the jaw's frame at the pick-up.
            turn = t["goal"].yaw - t["object"].yaw
            c, s = np.cos(turn), np.sin(turn)
            dx, dy = t["object"].x - g.x, t["object"].y - g.y
            tcp = (t["goal"].x - (c * dx - s * dy), t["goal"].y - (s * dx + c * dy), out.grasp_yaw + turn)
            held = world.snapshot(), robot.held, robot.grasp_tcp_height
            hang = np.degrees(world.tilt(name) - rest_tilt)
            for way in ("set down", "let go"):
                world.restore(held[0])
                robot.held, robot.grasp_tcp_height = held[1], held[2]
                before = {n: world.planar_pose(n) for n in NEIGHBOURS}
                if way == "let go":
                    robot._set_down = lambda *a, **k: None  # the placement as it was before the set-down
                placed = robot.place(*tcp)
                robot.__dict__.pop("_set_down", None)
                world.advance(0.5)
                row = rows.setdefault((name, way), {"trials": 0, "executed": 0, "toppled": 0, "within": 0, "off": [],
                                                    "knocked": 0})
                row["trials"] += 1
                if not placed.executed:
                    print(f"{name} trial {trial}, {way}: {placed.reason}", flush=True)
                    continue
                row["executed"] += 1
                p = world.planar_pose(name)
                off = float(np.hypot(p.x - t["goal"].x, p.y - t["goal"].y))
                toppled = abs(world.tilt(name) - rest_tilt) > TOPPLED
                knocked = sum(1 for n, b in before.items()
                              if np.hypot(world.planar_pose(n).x - b.x, world.planar_pose(n).y - b.y) > KNOCKED_MOVE
                              or world.tilt(n) > KNOCKED_TILT)
                row["toppled"] += toppled
                row["within"] += off <= 0.05
                row["off"].append(off)
                row["knocked"] += knocked
                print(f"{name} trial {trial}, {way}: hung {hang:.0f} deg in the jaw ({g.why}); "
                      f"{'toppled, ' if toppled else ''}{100 * off:.1f} cm from its goal"
                      f"{f', {knocked} neighbour(s) knocked' if knocked else ''}", flush=True)
    print(f"\n{time.perf_counter() - start:.0f} s\n")
    print("| object | placement | trials | placed | toppled | within 5 cm | mean distance cm | neighbours knocked |")
    print("|---|---|---|---|---|---|---|---|")
    for (name, way), r in rows.items():
        mean = f"{100 * np.mean(r['off']):.1f}" if r["off"] else "-"
        print(f"| {name} | {way} | {r['trials']} | {r['executed']} | {r['toppled']} | {r['within']} | {mean} | "
              f"{r['knocked']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
