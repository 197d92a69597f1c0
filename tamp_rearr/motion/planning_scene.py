"""A kinematic model of the scene for planning: the Panda among fixed obstacles.

Built from a snapshot of the world: the table and the bin, every object on the table fixed
where it is, and the held object (if any) fixed to the hand where the grasp put it, so
that trajectory optimisation keeps the *carried* object clear of everything too. Only
robot-versus-environment pairs are checked (pairs among obstacles are filtered, and the
held object is filtered against the hand and fingers that hold it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    table: tuple = ()  # GeometryIds of the table top
    obstacle_of: dict = field(default_factory=dict)  # GeometryId -> the name of the obstacle it belongs to
    held_geometries: tuple = ()  # GeometryIds of the held object (fixed to the hand)

    def min_distance(self, q: np.ndarray, influence: float = 0.05) -> float:
        """Smallest signed distance (m) between the robot (with what it holds) and anything
        else at configuration q (9 values: arm and fingers); `influence` caps the search."""
        return self._closest(q, set(), influence)

    def clearance(self, q: np.ndarray, skip=(), influence: float = 0.05) -> float:
        """Like min_distance, leaving out pairs with a geometry of the robot bodies named in
        `skip` (the fingers of a push, which are meant to touch)."""
        return self._closest(q, self._robot_geometries(skip), influence)

    def release_clearances(self, q: np.ndarray, influence: float = 0.05) -> tuple[float, float, float]:
        """What a placement's release pose comes to, from one distance query at configuration q
        (each figure `influence` where nothing comes nearer): the smallest signed distance (m)
        between the robot with what it holds and anything; the same leaving out the table
        (the neighbours; the held object is meant to end on the table); and between the held
        object alone and anything but the table."""
        table, held = set(self.table), set(self.held_geometries)
        everything = off_table = held_only = influence
        for p in self._pairs(q, influence):
            everything = min(everything, p.distance)
            if p.id_A in table or p.id_B in table:
                continue
            off_table = min(off_table, p.distance)
            if p.id_A in held or p.id_B in held:
                held_only = min(held_only, p.distance)
        return float(everything), float(off_table), float(held_only)

    def nearest_held_contact(self, q: np.ndarray, within: float):
        """The held object's nearest approach to anything but the table and the robot, closer
        than `within` (m) at configuration q: (signed distance, the world unit vector along
        which the held object moves to come clear), or None."""
        table, held = set(self.table), set(self.held_geometries)
        nearest = None
        for p in self._pairs(q, within):
            if (p.id_A in held) == (p.id_B in held) or p.id_A in table or p.id_B in table:
                continue
            if nearest is None or p.distance < nearest.distance:
                nearest = p
        if nearest is None:
            return None
        # nhat_BA_W points from B to A: the way A moves to come clear of B.
        return float(nearest.distance), np.asarray(nearest.nhat_BA_W) * (1.0 if nearest.id_A in held else -1.0)

    def finger_clearance(self, q: np.ndarray, influence: float = 0.05) -> float:
        """Smallest signed distance (m) between the two fingers and anything but the table and
        the held object (which the fingers are filtered against): how far the jaw may open
        before it touches a neighbour."""
        from tamp_rearr.assets.panda import FINGER_BODIES

        rest = [self.plant.get_body(i).name() for i in self.plant.GetBodyIndices(self.panda)]
        rest = [name for name in rest if name not in FINGER_BODIES]  # the held object is on the hand
        return self._closest(q, self._robot_geometries(rest) | set(self.table), influence)

    def obstacles_met(self, q: np.ndarray, within: float = 0.005) -> list[str]:
        """The obstacles that the robot (with what it holds) comes within `within` (m) of at
        configuration q, nearest first: what a refused pose would meet."""
        nearest = {}
        for p in self._pairs(q, within):
            name = self.obstacle_of.get(p.id_A) or self.obstacle_of.get(p.id_B)
            if name is not None and p.distance < nearest.get(name, np.inf):
                nearest[name] = p.distance
        return sorted(nearest, key=nearest.get)

    def _robot_geometries(self, names) -> set:
        """The collision geometries of the robot bodies named."""
        return {g for name in names
                for g in self.plant.GetCollisionGeometriesForBody(self.plant.GetBodyByName(name, self.panda))}

    def table_clearance(self, q: np.ndarray, influence: float = 0.3) -> float:
        """Smallest signed distance (m) between the table top and the robot with what it holds
        (`influence` where nothing comes nearer)."""
        table = set(self.table)
        return float(min((p.distance for p in self._pairs(q, influence)
                          if p.id_A in table or p.id_B in table), default=influence))

    def _closest(self, q: np.ndarray, left_out: set, influence: float) -> float:
        """Smallest signed distance over the pairs with no geometry in `left_out`."""
        return float(min((p.distance for p in self._pairs(q, influence)
                          if p.id_A not in left_out and p.id_B not in left_out), default=influence))

    def _pairs(self, q: np.ndarray, influence: float) -> list:
        """The signed-distance pairs (robot or held object against the rest; the collision
        filters leave out the others) closer than `influence` at configuration q."""
        self.plant.SetPositions(self.plant_context, q)
        query = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        return query.ComputeSignedDistancePairwiseClosestPoints(influence)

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
    names, obstacle_of = [], {}
    for model, X_WO in obstacles:
        for g in _add_object_geometry(plant, model, plant.world_body(), X_WO, f"obstacle_{model.name}"):
            obstacle_of[g] = model.name
        names.append(model.name)
    held_geometry = []
    if held is not None:
        model, X_HO = held
        held_geometry = _add_object_geometry(plant, model, plant.GetBodyByName("panda_hand", panda), X_HO,
                                             f"held_{model.name}")
    plant.Finalize()
    filter_self_collisions(plant, scene_graph, panda)
    manager = scene_graph.collision_filter_manager()
    # Table, bin and obstacles all hang on the world body.
    env = plant.GetCollisionGeometriesForBody(plant.world_body())
    manager.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(env)))
    if held_geometry:
        grip = [g for n in ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7", "panda_link8")
                for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(n, panda))]
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(held_geometry), GeometrySet(grip)))
    inspector = scene_graph.model_inspector()
    table = tuple(g for g in env if inspector.GetName(g).endswith("table_collision"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return PlanningScene(diagram, plant, scene_graph, context, plant.GetMyMutableContextFromRoot(context),
                         panda, held[0].name if held else None, tuple(names), table, obstacle_of,
                         tuple(held_geometry))


# Collision shapes of each object model in its body frame, read from its SDF once: a planning
# scene is built for every motion, and parsing ~20 SDFs each time cost 30 ms apiece (a quarter
# of a cluttered episode's wall time); registering the cached shapes costs a tenth of that.
_SHAPES: dict[str, list] = {}


def collision_shapes(model: ObjectModel) -> list:
    """[(shape, X_BG)] of the model's collision geometry, X_BG in its body's frame."""
    key = str(model.sdf)
    if key not in _SHAPES:
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        (instance,) = make_parser(plant, model.packages).AddModels(str(model.sdf))
        (index,) = plant.GetBodyIndices(instance)
        inspector = scene_graph.model_inspector()
        _SHAPES[key] = [(inspector.GetShape(g).Clone(), inspector.GetPoseInFrame(g))
                        for g in plant.GetCollisionGeometriesForBody(plant.get_body(index))]
    return _SHAPES[key]


def _add_object_geometry(plant, model: ObjectModel, body, X_BO, name: str) -> list:
    """The object's collision shapes fixed to `body` with the object's frame at X_BO; their ids."""
    from pydrake.multibody.plant import CoulombFriction

    friction = CoulombFriction(0.5, 0.5)  # never simulated: any value will do
    return [plant.RegisterCollisionGeometry(body, X_BO @ X_OG, shape, f"{name}_{i}", friction)
            for i, (shape, X_OG) in enumerate(collision_shapes(model))]
