"""A kinematic model of the scene for planning: the Panda among fixed obstacles.

Built from a snapshot of the world: the table and the bin, every object on the table welded
where it is, and the held object (if any) welded to the hand where the grasp put it, so
that trajectory optimisation keeps the *carried* object clear of everything too. Only
robot-versus-environment pairs are checked (pairs among obstacles are filtered, and the
held object is filtered against the hand and fingers that hold it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.assets.object_folder import make_parser
from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.assets.panda import add_panda, filter_self_collisions
from tamp_rearr.config import WorldConfig


@dataclass
class PlanningScene:
    diagram: object
    plant: object
    scene_graph: object
    context: object  # root context
    plant_context: object
    panda: object  # ModelInstanceIndex
    held: str | None
    obstacles: tuple[str, ...]

    def min_distance(self, q: np.ndarray, influence: float = 0.05) -> float:
        """Smallest signed distance (m) between the robot (with what it holds) and anything
        else at configuration q (9 values: arm and fingers); `influence` caps the search."""
        return self.clearance(q, (), influence)

    def clearance(self, q: np.ndarray, skip=(), influence: float = 0.05) -> float:
        """Like min_distance, leaving out pairs with a geometry of the robot bodies named in
        `skip` (the fingers of a push, which are meant to touch)."""
        skipped = {g for name in skip
                   for g in self.plant.GetCollisionGeometriesForBody(self.plant.GetBodyByName(name, self.panda))}
        self.plant.SetPositions(self.plant_context, q)
        query = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(influence)
        return float(min((p.distance for p in pairs if p.id_A not in skipped and p.id_B not in skipped),
                         default=influence))

    def tcp_pose(self, q: np.ndarray):
        self.plant.SetPositions(self.plant_context, q)
        return self.plant.GetFrameByName("panda_hand_tcp").CalcPoseInWorld(self.plant_context)


def build_planning_scene(config: WorldConfig, obstacles: list[tuple[ObjectModel, object]],
                         held: tuple[ObjectModel, object] | None = None) -> PlanningScene:
    """obstacles: (model, X_WO) pairs; held: (model, X_HO) with X_HO the object's pose in the
    `panda_hand` frame."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from tamp_rearr.sim.world import _add_table_and_bin

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    _add_table_and_bin(plant, config)
    panda = add_panda(plant)
    env_bodies = [plant.world_body()]
    names = []
    for model, X_WO in obstacles:
        body = _weld_object(plant, model, plant.world_frame(), X_WO, f"obstacle_{model.name}")
        env_bodies.append(body)
        names.append(model.name)
    held_body = None
    if held is not None:
        model, X_HO = held
        held_body = _weld_object(plant, model, plant.GetFrameByName("panda_hand", panda), X_HO, f"held_{model.name}")
    plant.Finalize()
    filter_self_collisions(plant, scene_graph, panda)
    manager = scene_graph.collision_filter_manager()
    env = [g for b in env_bodies for g in plant.GetCollisionGeometriesForBody(b)]
    manager.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(env)))
    if held_body is not None:
        grip = [g for n in ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7", "panda_link8")
                for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(n, panda))]
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(plant.GetCollisionGeometriesForBody(held_body)), GeometrySet(grip)))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return PlanningScene(diagram, plant, scene_graph, context, plant.GetMyMutableContextFromRoot(context),
                         panda, held[0].name if held else None, tuple(names))


def _weld_object(plant, model: ObjectModel, parent_frame, X_PO, instance_name: str):
    parser = make_parser(plant, model.packages)
    parser.SetAutoRenaming(True)
    (instance,) = parser.AddModels(str(model.sdf))
    plant.RenameModelInstance(instance, instance_name)
    (index,) = plant.GetBodyIndices(instance)
    body = plant.get_body(index)
    plant.WeldFrames(parent_frame, body.body_frame(), X_PO)
    return body
