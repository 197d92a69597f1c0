"""The privileged oracle solves episodes end to end through the primitives."""

import json

from conftest import SCENARIOS
from tamp_rearr.cli import main


def test_oracle_completes_a_small_episode_with_a_swap(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "quickstart.yaml"), "--episodes", "1", "--out", str(out), "--policy", "oracle"]) == 0
    row = json.loads((out / "episode_0000" / "result.json").read_text())
    assert row["swaps"] >= 1 and row["targets"] < row["objects"]
    assert row["completed"], row
    assert row["position_error_cm"] < 5.0  # the completion tolerance; a lying marker rolls a little on release
    steps = [json.loads(line) for line in (out / "episode_0000" / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == row["steps_logged"] and any(s["action"]["kind"] == "DISCARD" for s in steps)
    summary = json.loads((out / "results.json").read_text())["summary"]
    assert summary["completion"] == 1.0
    assert "completion 100.00 %" in capsys.readouterr().out


def test_a_goal_placement_that_cannot_be_planned_is_tried_at_yaws_that_look_the_same_then_turned():
    # 3-7 swap episodes 12 and 17: a gelatin box and a strawberry went from their pick-up spot to
    # their unreachable goal yaw and back three times each, and both episodes were lost.
    from types import SimpleNamespace

    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    from tamp_rearr.policy.oracle import MAX_PLACEMENTS, OraclePolicy, goal_yaws
    from tamp_rearr.sim.metrics import yaw_error
    from tamp_rearr.types import PlanarPose

    tried = []

    class Env:  # the goal's yaw and its half-turn cannot be planned; the next one can
        budget_left = 20

        def execute(self, action, decision):
            tried.append(decision["why"])
            return SimpleNamespace(executed=len(tried) == 3)

    oracle = OraclePolicy()
    oracle.placements = {}
    state = {"models": {"box": SimpleNamespace(symmetry=2)},
             "X_TO": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.03])}  # held straight under the TCP
    assert oracle._place_home(Env(), state, "box", PlanarPose(0.5, 0.1, 0.0, 0.3), {"object": "box"})
    assert tried == ["target to its goal"] * 2 + ["target to its goal, turned (its goal's yaw cannot be planned)"]
    assert oracle.placements["box"] == MAX_PLACEMENTS  # home by position: not placed again for its yaw
    # The yaws: the goal's, those the symmetry makes the same, then turned ones; a round object
    # looks the same at every yaw.
    box = goal_yaws(0.3, 2)
    assert [t for _, t in box[:2]] == [False, False] and yaw_error(box[1][0], 0.3, 2) < 1e-9 and all(t for _, t in box[2:])
    assert not any(t for _, t in goal_yaws(0.3, 0))



def test_a_held_target_whose_goal_no_yaw_reached_goes_to_a_buffer_without_trying_them_again():
    # 3-7 swap episode 17: each time round, the seven placements that had just failed were tried
    # a second time before the strawberry went to a buffer.
    from types import SimpleNamespace

    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    from tamp_rearr.policy.oracle import OraclePolicy
    from tamp_rearr.types import PlanarPose

    tried = []

    class Env:
        budget_left = 20

        def execute(self, action, decision):
            tried.append(decision["why"])
            return SimpleNamespace(executed=decision["why"] == "held target to a buffer")

    oracle = OraclePolicy()
    oracle.placements, oracle.goal_failed, oracle.spot_failed = {}, "box", None
    oracle._goal_blockers = lambda name, state: []
    oracle._pending = lambda state: {"targets": ["box"], "non_targets": []}
    oracle._would_block = lambda env, state, target, pending, at=None: None
    oracle._buffer_spots = lambda name, state, env=None, pending=(): [PlanarPose(0.4, 0.0, 0.0, 0.0)]
    state = {"held": "box", "models": {"box": SimpleNamespace(symmetry=2)},
             "spec": SimpleNamespace(non_targets=[], goal_poses={"box": PlanarPose(0.5, 0.1, 0.0, 0.3)}),
             "poses": {"box": PlanarPose(0.6, -0.1, 0.0, 0.0)},
             "X_TO": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.03])}
    oracle._settle_held(Env(), state, {})
    assert tried == ["held target to a buffer"]
    oracle.goal_failed, tried[:] = None, []  # a fresh hold: its goal is tried first
    oracle._settle_held(Env(), state, {})
    assert tried[0] == "target to its goal" and tried[-1] == "held target to a buffer"


def test_a_target_whose_goal_would_keep_the_hand_from_another_targets_goal_waits():
    # 3-7 swap episode 17: a mustard bottle went home first and then stood 8-10 cm from the
    # strawberry's goal, in the way of the hand at every yaw, and the strawberry never got home.
    import types
    from types import SimpleNamespace

    import numpy as np

    from tamp_rearr.assets.builtin_objects import builtin_library
    from tamp_rearr.config import MotionConfig, WorldConfig
    from tamp_rearr.motion.primitives import PandaPrimitives
    from tamp_rearr.policy.oracle import OraclePolicy
    from tamp_rearr.sim.env import SimEnv
    from tamp_rearr.sim.world import World, planar_transform
    from tamp_rearr.types import PlanarPose

    lib = builtin_library()
    models = {n: lib[n] for n in ("foam_brick", "sugar_box")}
    world = World(WorldConfig(), list(models.values()))
    poses = {"foam_brick": PlanarPose(0.50, -0.20, 0.0, 0.0), "sugar_box": PlanarPose(0.35, -0.32, 0.0, 0.0)}
    for name, pose in poses.items():
        world.set_pose(name, pose)
    env = SimpleNamespace(robot=PandaPrimitives(world, models, WorldConfig(), MotionConfig()))
    env.privileged_grasp_feasible = types.MethodType(SimEnv.privileged_grasp_feasible, env)
    env.privileged_any_grasp_feasible = types.MethodType(SimEnv.privileged_any_grasp_feasible, env)
    brick_goal = PlanarPose(0.50, 0.10, 0.0, 0.0)

    def state(box_goal):
        return {"spec": SimpleNamespace(goal_poses={"foam_brick": brick_goal, "sugar_box": box_goal}),
                "poses": poses, "models": models, "X": {n: planar_transform(p) for n, p in poses.items()}}

    oracle = OraclePolicy()
    # Beside a corner of the brick's goal, turned 45 degrees: in the way of the 20 cm hand
    # whether it comes down across the brick's width or along it.
    in_the_way = PlanarPose(0.56, 0.035, 0.0, np.pi / 4)
    assert oracle._would_block(env, state(in_the_way), "sugar_box", ["foam_brick", "sugar_box"]) == "foam_brick's goal"
    # Standing well clear of the hand's reach, it goes home at once.
    clear = PlanarPose(0.35, 0.32, 0.0, 0.0)
    assert oracle._would_block(env, state(clear), "sugar_box", ["foam_brick", "sugar_box"]) is None
    # The brick's goal does not keep the hand from the box, wherever the box's goal is.
    assert oracle._would_block(env, state(in_the_way), "foam_brick", ["foam_brick", "sugar_box"]) is None


def test_a_neighbour_placed_at_its_own_goal_does_not_block_a_goal_the_generator_put_3mm_from_it():
    # 3-7 swap episode 2: a screwdriver, once home, counted as standing on the brick's goal
    # beside it (goals may be 3 mm apart), and the brick never went home.
    from types import SimpleNamespace

    import numpy as np

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.oracle import OraclePolicy
    from tamp_rearr.types import PlanarPose

    square = SimpleNamespace(footprint=np.array([[-0.03, -0.03], [0.03, -0.03], [0.03, 0.03], [-0.03, 0.03]]))
    goals = {"brick": PlanarPose(0.50, 0.0, 0.0, 0.0), "driver": PlanarPose(0.50, 0.063, 0.0, 0.0)}

    def blockers(poses, targets=("brick", "driver")):
        state = {"spec": SimpleNamespace(goal_poses={t: goals[t] for t in targets}), "poses": poses,
                 "centres": poses, "models": {n: square for n in poses}, "world_config": WorldConfig()}
        return OraclePolicy()._goal_blockers("brick", state)

    at_home = {"brick": PlanarPose(0.35, -0.2, 0.0, 0.0), "driver": PlanarPose(0.50, 0.062, 0.0, 0.0)}
    assert blockers(at_home) == []
    # The same spot held by an object that is not at its own goal is in the way (5 mm margin) ...
    assert blockers(at_home, targets=("brick",)) == ["driver"]
    # ... and so is a home object that really stands on the goal.
    assert blockers({**at_home, "driver": PlanarPose(0.50, 0.055, 0.0, 0.0)}) == ["driver"]


def test_a_target_near_its_goal_that_no_grasp_reaches_is_not_pushed_away_from_it():
    # 16-20 episode 1 at c6bd22a: a pudding box placed a little off its goal, then boxed in,
    # was pushed "to singulate" three times and ended 12 cm from its goal.
    from types import SimpleNamespace

    from tamp_rearr.config import WorldConfig
    from tamp_rearr.policy.oracle import OraclePolicy
    from tamp_rearr.types import PlanarPose

    import numpy as np

    square = SimpleNamespace(footprint=np.array([[-0.03, -0.03], [0.03, -0.03], [0.03, 0.03], [-0.03, 0.03]]))
    goal = PlanarPose(0.40, -0.10, 0.0, 0.0)
    oracle = OraclePolicy()
    oracle.unreachable = set()  # as run() starts it
    pushed = []
    oracle._pick = lambda *args, **kwargs: False  # no grasp reaches anything
    oracle._push_out = lambda env, state, name, failures: pushed.append(name) or True
    oracle._goal_blockers = lambda t, state: []
    oracle._would_block = lambda *args, **kwargs: None

    def step(at):
        state = {"spec": SimpleNamespace(goal_poses={"box": goal}, targets=["box"]),
                 "poses": {"box": at}, "centres": {"box": at}, "models": {"box": square},
                 "world_config": WorldConfig()}
        pushed.clear()
        return oracle._step(None, state, {"non_targets": [], "targets": ["box"]}, {})

    assert step(PlanarPose(0.42, -0.09, 0.0, 0.0)) is False and pushed == []  # 2 cm off: left there
    assert step(PlanarPose(0.48, -0.10, 0.0, 0.0)) is True and pushed == ["box"]  # 8 cm off: pushed free
