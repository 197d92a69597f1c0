"""from-step printing, every 0.1 s of simulated time, the tilt and place of one object and the
TCP, with the primitive's phase (the calling method): python topple_trace.py EPISODE STEP OUT
OBJECT [LAST_STEP]. Stops after LAST_STEP (default STEP) has been logged."""
import inspect
import sys

import numpy as np

from tamp_rearr import cli
from tamp_rearr.motion import primitives as P
from tamp_rearr.sim import world as W

ep, step, out, name = sys.argv[1:5]
last = int(sys.argv[5]) if len(sys.argv) > 5 else int(step)
orig_advance = W.World.advance
clock = {"next": 0.0}


def phase() -> str:
    names = [f.function for f in inspect.stack()[2:9]]
    return "/".join(n for n in names if not n.startswith("_follow") and n != "advance")[:80]


def traced(self, dt, *a, **k):
    res = orig_advance(self, dt, *a, **k)
    t = self.context.get_time()
    toucher = robot_contact(self)
    if toucher and clock.get("touching") != toucher:
        print(f"ROBOT_CONTACT t={t:.3f} {toucher} tcp={np.round(self.tcp_pose().translation(), 3)} "
              f"fingers={self.finger_width():.4f} {phase()}", flush=True)
        robot = ROBOT.get("it")
        if robot is not None:
            scene = robot._scene()
            q = np.r_[self.arm_positions(), self.finger_width() / 2, self.finger_width() / 2]
            print(f"PLANNING_SCENE_AT_ACTUAL_Q min_distance={scene.min_distance(q):.4f} "
                  f"met={scene.obstacles_met(q, 0.01)}", flush=True)
    clock["touching"] = toucher
    if not clock.get("met") and self.tilt(name) > 0.002:
        clock["met"] = True
        print_contacts(self, t)
    if t >= clock["next"]:
        clock["next"] = t + 0.1
        p = self.planar_pose(name)
        tcp = self.tcp_pose().translation()
        print(f"TRACE t={t:7.2f} {name} tilt={self.tilt(name):.3f} at=({p.x:.3f},{p.y:.3f},{p.z:.3f}) "
              f"tcp=({tcp[0]:.3f},{tcp[1]:.3f},{tcp[2]:.3f}) {phase()}", flush=True)
    return res


def robot_contact(world) -> str:
    """The robot geometries touching the object now (hydroelastic surfaces and point pairs)."""
    plant, inspector = world.plant, world.scene_graph.model_inspector()
    results = plant.get_contact_results_output_port().Eval(world.plant_context)
    out = set()
    for i in range(results.num_hydroelastic_contacts()):
        s = results.hydroelastic_contact_info(i).contact_surface()
        a, b = inspector.GetName(s.id_M()), inspector.GetName(s.id_N())
        if name in a + b and "panda" in a + b:
            out.add(a if "panda" in a else b)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        a, b = plant.get_body(info.bodyA_index()).name(), plant.get_body(info.bodyB_index()).name()
        if name in (a, b) and any(n.startswith("panda") for n in (a, b)):
            out.add(a if a.startswith("panda") else b)
    return ",".join(sorted(out))


def print_contacts(world, t):
    """What touches the object the first time it tilts, and the arm's tracking error."""
    plant, ctx = world.plant, world.plant_context
    body = plant.GetBodyByName(name) if plant.HasBodyNamed(name) else None
    results = plant.get_contact_results_output_port().Eval(ctx)
    inspector = world.scene_graph.model_inspector()
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        a, b = plant.get_body(info.bodyA_index()).name(), plant.get_body(info.bodyB_index()).name()
        print(f"CONTACT t={t:.2f} point pair {a} - {b} at {np.round(info.contact_point(), 3)}", flush=True)
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        s = info.contact_surface()
        a = inspector.GetName(s.id_M()); b = inspector.GetName(s.id_N())
        print(f"CONTACT t={t:.2f} hydroelastic {a} - {b} at {np.round(s.centroid(), 3)}", flush=True)
    command = world.diagram.get_input_port(0).Eval(world.context)
    print(f"TRACKING t={t:.2f} q={np.round(world.arm_positions(), 3)} commanded={np.round(command[:7], 3)}", flush=True)


W.World.advance = traced
orig_finish = P.PandaPrimitives._finish
done = {"n": int(step)}


def finish(self, out_):
    res = orig_finish(self, out_)
    print(f"STEP {done['n']} {out_.primitive} {out_.reason}", flush=True)
    done["n"] += 1
    if done["n"] > last:
        sys.exit(0)
    return res


P.PandaPrimitives._finish = finish
ROBOT = {}
orig_scene = P.PandaPrimitives._scene


def remembering_scene(self, *a, **k):
    ROBOT["it"] = self
    return orig_scene(self, *a, **k)


P.PandaPrimitives._scene = remembering_scene
orig_plan = P.plan_transfer


def traced_plan(*a, **k):
    plan = orig_plan(*a, **k)
    print(f"PLAN_TRANSFER success={plan.success} method={getattr(plan, 'method', '?')} "
          f"details={ {key: v for key, v in plan.details.items() if not key.endswith('call')} } fingers={a[3]}",
          flush=True)
    return plan


P.plan_transfer = traced_plan
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
