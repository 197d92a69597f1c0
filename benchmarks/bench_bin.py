"""Bin capacity: objects grasped and discarded one after another into one bin.

    python benchmarks/bench_bin.py [--bin-size 0.40,0.26,0.14] [--bin-center 0.45,-0.51]
                                   [--objects bowl,mustard_bottle,...]

A 16-20-object episode discards 10-14 objects into the side bin. Each object in turn is set
down at one spot on the empty table, grasped (the oracle's grasp choice: this measures the
bin and the DISCARD primitive, not perception) and discarded; after each drop the script
prints how many of the objects so far lie in the bin by the benchmark's own `in_bin`, and at
the end which did not. The default objects are the 14 biggest of the built-in library but
one (the largest set of non-targets an episode can have, about 6.5 litres of bounding prisms).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

DEFAULT_OBJECTS = ("bowl,mustard_bottle,sugar_box,mug,potted_meat_can,pudding_box,tomato_soup_can,banana,pear,"
                   "apple,orange,cup_d,foam_brick,rubiks_cube")


def _floats(text: str, n: int, name: str) -> tuple:
    values = tuple(float(v) for v in text.split(","))
    if len(values) != n:
        raise SystemExit(f"{name}: expected {n} comma-separated numbers, got {text!r}")
    return values


def main(argv=None) -> int:
    from tamp_rearr.assets.builtin_objects import builtin_library
    from tamp_rearr.config import MotionConfig, WorldConfig
    from tamp_rearr.motion.primitives import PandaPrimitives
    from tamp_rearr.policy.oracle import grasp_candidates
    from tamp_rearr.sim.metrics import in_bin
    from tamp_rearr.sim.world import World
    from tamp_rearr.types import PlanarPose

    default = WorldConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin-size", default=",".join(str(v) for v in default.bin_size))
    ap.add_argument("--bin-center", default=",".join(str(v) for v in default.bin_center))
    ap.add_argument("--objects", default=DEFAULT_OBJECTS)
    args = ap.parse_args(argv)
    world_cfg = replace(default, bin_size=_floats(args.bin_size, 3, "--bin-size"),
                        bin_center=_floats(args.bin_center, 2, "--bin-center"))
    names = args.objects.split(",")
    library = builtin_library()
    unknown = [n for n in names if n not in library]
    if unknown:
        raise SystemExit(f"--objects: not in the built-in library: {', '.join(unknown)}")
    models = {n: library[n] for n in names}
    world = World(world_cfg, list(models.values()))
    robot = PandaPrimitives(world, models, world_cfg, MotionConfig())
    world.reset()
    start = time.perf_counter()
    skipped = []
    print(f"bin {world_cfg.bin_size} m at {world_cfg.bin_center}")
    for i, name in enumerate(names):
        world.set_pose(name, PlanarPose(0.5, 0.05, 0.0, 0.3 * i))
        world.advance(0.5)
        held = False
        for c in grasp_candidates(models[name], world.planar_pose(name))[:4]:
            if robot.grasp(c.x, c.y, c.z, c.theta).held == name:
                held = True
                break
        if not held:
            print(f"{i + 1:2d} {name}: not grasped, left out")
            world.park([name])
            skipped.append(name)
            continue
        out = robot.discard()
        world.advance(0.5)
        inside = sum(n in world.in_scene() and in_bin(world.planar_pose(n), world_cfg) for n in names[:i + 1])
        print(f"{i + 1:2d} {name}: {out.reason}; in the bin {inside} of {i + 1} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
    world.advance(1.0)
    # An object that fell off the table is taken out of the scene (parked): lost as well.
    lost = [n for n in names if n not in skipped
            and (n not in world.in_scene() or not in_bin(world.planar_pose(n), world_cfg))]
    print(f"in the bin at the end: {len(names) - len(skipped) - len(lost)} of {len(names) - len(skipped)} "
          f"discarded; not in it: {', '.join(lost) or 'none'}")
    for n in lost:
        p = world.planar_pose(n) if n in world.in_scene() else None
        print(f"  {n}: " + ("fell off the table" if p is None else f"at x {p.x:.3f}, y {p.y:.3f}, z {p.z:.3f} m"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
