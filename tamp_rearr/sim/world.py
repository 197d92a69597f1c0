"""The simulated workcell: table, side bin, Panda, objects and an overhead RGB-D camera.

One `World` is one Drake diagram (MultibodyPlant + SceneGraph, optionally Meshcat) with its
simulator, and an RGB-D camera on an unsimulated copy of the workcell (`_CameraView`). It
knows nothing about episodes or policies: callers pose objects, advance time and render.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp_rearr.assets.object_folder import make_parser
from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.assets.gantry_hand import HAND_REST, add_gantry_hand
from tamp_rearr.assets.panda import FINGER_BODIES, FINGERS_OPEN, Q_OBSERVE, add_panda, filter_self_collisions
from tamp_rearr.config import WorldConfig
from tamp_rearr.types import Observation, PlanarPose

TABLE_THICKNESS = 0.05
TABLE_X = (-0.25, 1.0)
TABLE_Y = (-0.8, 0.8)
RENDERER = "vtk"
HYDRO_RESOLUTION = 0.005  # m, the hydroelastic meshing hint (boxes and convex hulls ignore it)
# Parked objects (not in the current scene) wait below the table, in a grid 25 cm apart,
# hidden from the camera (and from Meshcat's view from above) by the table.
PARK_Z = -1.0
# The robots a world can hold: the Panda arm, or its hand alone on a gantry (Q-net training).
# Each: (builder, rest pose of its positioning joints).
ROBOTS = {"panda": (add_panda, Q_OBSERVE), "gantry_hand": (add_gantry_hand, HAND_REST)}
# Below this an object has fallen off the table.
FLOOR_Z = -0.3
# Sleeping objects. Nearly all of a cluttered episode's wall time is the contact solver working
# on objects at rest (93 % in SAP for 16 resting objects). An object in the scene that has come
# to rest, with nothing that moves (the robot, a moving object) within SLEEP_DISTANCE of it, is
# locked: it keeps its pose and leaves the solver. It wakes (is unlocked, at rest) as soon as
# anything that moves comes within WAKE_DISTANCE, checked before every advance and at least every
# WAKE_CHECK of simulated time: more than the hand or a falling object travels in that time.
# At rest is by displacement between two looks SLEEP_CHECK apart, not by velocity: resting
# objects' velocities jitter (up to 5 mm/s and 0.5 rad/s) while they move by hundredths of a mm.
REST_SHIFT = 0.0003  # m, and REST_TURN rad, between two looks: at rest
REST_TURN = np.radians(0.3)
MOVING_SPEED = 0.02  # m/s: an awake object faster than this (beyond the jitter) wakes its neighbours
SLEEP_DISTANCE = 0.06  # m
WAKE_DISTANCE = 0.03  # m
WAKE_CHECK = 0.005  # s
SLEEP_CHECK = 0.05  # s of simulated time between looks for objects to put to sleep
# What rests on what: two objects within SUPPORT_GAP, the contact normal within SUPPORT_CONE
# of vertical. Resting contacts sit at -0.02 to 0 mm; 1 mm leaves room for the jitter. 60 deg
# takes in a mug's rim on a box's edge (25 deg off vertical) and leaves out side-by-side
# contacts (near horizontal).
SUPPORT_GAP = 0.001
SUPPORT_CONE = np.radians(60.0)


def camera_pose(config: WorldConfig):
    """Camera at `config.camera.position`, optical axis straight down, image right = world +y."""
    from pydrake.math import RigidTransform, RotationMatrix

    R_WC = RotationMatrix(np.array([[0.0, 1.0, 0.0],
                                    [1.0, 0.0, 0.0],
                                    [0.0, 0.0, -1.0]]))
    return RigidTransform(R_WC, np.array(config.camera.position))


def intrinsics_matrix(config: WorldConfig) -> np.ndarray:
    c = config.camera
    return np.array([[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]])


def _add_box(plant, name, size, xyz, rgba, friction=None, collide=True, collision_body=None):
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    X = RigidTransform(np.asarray(xyz, dtype=float))
    plant.RegisterVisualGeometry(plant.world_body(), X, Box(*size), f"{name}_visual", np.asarray(rgba))
    if collide:
        body = collision_body or plant.world_body()
        plant.RegisterCollisionGeometry(body, X, Box(*size), f"{name}_collision",
                                        CoulombFriction(friction, friction))


def _add_table_and_bin(plant, config: WorldConfig, collision_body=None):
    """Table, workspace tape and bin. Their visual geometry hangs on the world body (render
    label 0: not an object); their collision geometry on `collision_body` (default: the world
    body)."""
    mu = config.physics.table_friction
    tx, ty = TABLE_X, TABLE_Y
    _add_box(plant, "table", (tx[1] - tx[0], ty[1] - ty[0], TABLE_THICKNESS),
             ((tx[0] + tx[1]) / 2, (ty[0] + ty[1]) / 2, -TABLE_THICKNESS / 2), (0.78, 0.66, 0.50, 1), mu,
             collision_body=collision_body)
    # Workspace border: visual-only tape lines 6 mm wide on the table top.
    (x0, x1), (y0, y1) = config.workspace_x, config.workspace_y
    tape, z = 0.006, 0.0003
    for name, size, xyz in (
        ("tape_near", (tape, y1 - y0 + tape, 0.0005), (x0 - tape / 2, (y0 + y1) / 2, z)),
        ("tape_far", (tape, y1 - y0 + tape, 0.0005), (x1 + tape / 2, (y0 + y1) / 2, z)),
        ("tape_left", (x1 - x0 + 2 * tape, tape, 0.0005), ((x0 + x1) / 2, y1 + tape / 2, z)),
        ("tape_right", (x1 - x0 + 2 * tape, tape, 0.0005), ((x0 + x1) / 2, y0 - tape / 2, z)),
    ):
        _add_box(plant, name, size, xyz, (0.15, 0.15, 0.15, 1), collide=False)
    # The bin: a floor and four walls standing on the table.
    for name, size, xyz in config.bin_boxes():
        _add_box(plant, name, size, xyz, (0.25, 0.45, 0.30, 1), mu, collision_body=collision_body)


def _add_camera(builder, scene_graph, config: WorldConfig):
    from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
                                  LightParameter, MakeRenderEngineVtk, RenderCameraCore,
                                  RenderEngineVtkParams, SceneGraph)
    from pydrake.systems.sensors import CameraInfo, RgbdSensor

    c = config.camera
    params = RenderEngineVtkParams()
    # The default single head light is dim; a key light from above-front and a fill light
    # from the side give evenly exposed colours without blown-out tops.
    params.lights = [
        LightParameter(type="directional", frame="world", direction=[0.3, 0.2, -1.0], intensity=0.55),
        LightParameter(type="directional", frame="world", direction=[-0.4, -0.5, -0.8], intensity=0.25),
        LightParameter(type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=0.2),
    ]
    scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))
    info = CameraInfo(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
    near, far = c.depth_range
    core = RenderCameraCore(RENDERER, info, ClippingRange(0.05, far + 0.5), _identity())
    sensor = builder.AddSystem(RgbdSensor(
        SceneGraph.world_frame_id(),
        camera_pose(config), ColorRenderCamera(core, False), DepthRenderCamera(core, DepthRange(near, far))))
    sensor.set_name("camera")
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def _add_workcell(plant, config: WorldConfig, robot: str, objects: list[ObjectModel]):
    """Table, bin, robot and objects, always in this order: the simulated plant and the
    camera's copy (`_CameraView`) must number their bodies, and so their labels, alike.
    Returns the robot's model instance and the objects' handles by name.

    The table's and bin's collision geometry hangs on a body welded to the world, not on the
    world body itself: Drake 1.51 crashes stepping a plant with a locked body (`World`'s
    sleeping objects) in contact with world-body geometry (drake issue #24773)."""
    from pydrake.multibody.tree import SpatialInertia

    fixed = plant.AddRigidBody("workcell", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.WeldFrames(plant.world_frame(), fixed.body_frame())
    _add_table_and_bin(plant, config, collision_body=fixed)
    robot_instance = ROBOTS[robot][0](plant)
    handles = {}
    for model in objects:
        if model.name in handles:
            raise ValueError(f"object {model.name!r} listed twice")
        (instance,) = make_parser(plant, model.packages).AddModels(str(model.sdf))
        (body_index,) = plant.GetBodyIndices(instance)
        handles[model.name] = ObjectHandle(model, instance, plant.get_body(body_index), -1)
    return robot_instance, handles


class _CameraView:
    """The RGB-D camera, on a copy of the workcell that is never simulated, posed from the
    simulation whenever an image is taken. A render engine in the simulated diagram would be
    sent every geometry's pose at every 1 ms step, images or not: with 23 objects that cost
    0.27 s of wall time per simulated second, more than the arm's own dynamics."""

    def __init__(self, config: WorldConfig, robot: str, objects: list[ObjectModel]):
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        builder = DiagramBuilder()
        self.plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        _add_workcell(self.plant, config, robot, objects)
        self.plant.Finalize()
        self.camera = _add_camera(builder, scene_graph, config)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.camera_context = self.camera.GetMyContextFromRoot(self.context)

    def render(self, q: np.ndarray):
        """(RGBA, depth, label) images of the workcell at the simulated plant's positions q."""
        self.plant.SetPositions(self.plant_context, q)
        cam = self.camera
        rgba = cam.color_image_output_port().Eval(self.camera_context).data
        depth = np.array(cam.depth_image_32F_output_port().Eval(self.camera_context).data[:, :, 0])
        label = np.array(cam.label_image_output_port().Eval(self.camera_context).data[:, :, 0], dtype=np.int32)
        return rgba, depth, label


def _soft_fingers(plant, scene_graph, robot, object_bodies, modulus: float) -> None:
    """Hydroelastic properties for the grip: the robot's fingers compliant, every object rigid.
    A finger touching an object then makes a contact patch, whose friction resists the object
    turning about the line between the fingers; no other pair has a compliant side, so objects
    among themselves, on the table and in the bin keep point contact (the fallback)."""
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddRigidHydroelasticProperties,
                                  ProximityProperties, RoleAssign)

    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()

    def assign(body, add):
        for gid in plant.GetCollisionGeometriesForBody(body):
            props = ProximityProperties(inspector.GetProximityProperties(gid))  # keeps the friction
            add(props)
            scene_graph.AssignRole(source, gid, props, RoleAssign.kReplace)
    for name in FINGER_BODIES:
        assign(plant.GetBodyByName(name, robot), lambda props: AddCompliantHydroelasticProperties(
            HYDRO_RESOLUTION, modulus, props))
    for body in object_bodies:
        assign(body, lambda props: AddRigidHydroelasticProperties(HYDRO_RESOLUTION, props))


def planar_transform(pose: PlanarPose):
    """RigidTransform of an object standing at a planar pose (its resting orientation)."""
    from pydrake.math import RigidTransform, RollPitchYaw

    return RigidTransform(RollPitchYaw(0.0, 0.0, pose.yaw), [pose.x, pose.y, pose.z])


def _identity():
    from pydrake.math import RigidTransform

    return RigidTransform()


@dataclass
class ObjectHandle:
    model: ObjectModel
    instance: object  # ModelInstanceIndex
    body: object  # RigidBody
    label: int


class World:
    """A built workcell with a live simulator. Objects are addressed by model name.

    `robot`: "panda" (the arm; the default) or "gantry_hand" (the hand alone, see
    assets/gantry_hand.py). The robot's positioning joints are its "arm": seven joint angles
    for the Panda, the TCP's (x, y, z, yaw) for the gantry hand; both end in two fingers."""

    def __init__(self, config: WorldConfig, objects: list[ObjectModel], meshcat=None, robot: str = "panda"):
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
        from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder

        self.config = config
        p = config.physics
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
            time_step=p.time_step, contact_model=p.contact_model,
            discrete_contact_approximation=p.discrete_contact_approximation,
            penetration_allowance=p.penetration_allowance), builder)
        self.plant, self.scene_graph = plant, scene_graph
        if robot not in ROBOTS:
            raise ValueError(f"unknown robot {robot!r}; expected one of {sorted(ROBOTS)}")
        self.robot_kind = robot
        self.rest_pose = ROBOTS[robot][1]
        self.panda, handles = _add_workcell(plant, config, robot, objects)  # (the name predates the hand)
        plant.Finalize()
        filter_self_collisions(plant, scene_graph, self.panda)
        if p.contact_model != "point":
            _soft_fingers(plant, scene_graph, self.panda, [h.body for h in handles.values()],
                          p.finger_hydroelastic_modulus)
        for h in handles.values():
            h.label = int(h.body.index())  # MultibodyPlant labels each body's geometry by index
        self.objects = handles
        self._parked: set[str] = set()
        self.asleep: set[str] = set()  # objects locked at rest (see REST_SHIFT)
        self.sleeping_enabled = p.sleeping  # (PhysicsConfig.sleeping)
        self._next_sleep_check = 0.0
        self._last_look: dict = {}  # object -> its pose at the last look for resting objects
        # Each body's collision geometry as spheres (centre in the body frame, radius) about
        # their bounding boxes: what is near what, for sleeping, at the cost of a few poses.
        self._robot_spheres = [(plant.get_body(b), *_bounding_spheres(plant, scene_graph, plant.get_body(b)))
                               for b in plant.GetBodyIndices(self.panda)]
        self._object_spheres = {name: _bounding_spheres(plant, scene_graph, h.body) for name, h in handles.items()}
        # Contact among sleeping objects, the table and the bin is filtered out of the geometry
        # queries too (a transient filter, redeclared as objects sleep and wake).
        self._fixed_geometries = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("workcell"))
        self._sleep_filter = None
        # Velocity indices of the robot's joints, in actuator order.
        self._panda_dofs = np.array([plant.get_joint_actuator(a).joint().velocity_start()
                                     for a in plant.GetJointActuatorIndices(self.panda)])
        self._slot = {name: i for i, name in enumerate(sorted(handles))}
        builder.ExportInput(plant.get_desired_state_input_port(self.panda), "panda_desired_state")
        builder.ExportInput(plant.get_actuation_input_port(self.panda), "panda_feedforward_torque")
        self.meshcat = meshcat
        self.visualizer = None
        if meshcat is not None:
            self.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                             MeshcatVisualizerParams(role=Role.kIllustration))
            # Look at the workcell from the front right, above the table.
            meshcat.SetCameraPose(np.array([1.55, 0.85, 1.05]), np.array([0.4, -0.12, 0.05]))
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        # A second context for planning queries (IK, distances) that leaves the simulation alone.
        self._scratch_root = self.diagram.CreateDefaultContext()
        self.scratch_plant_context = plant.GetMyMutableContextFromRoot(self._scratch_root)
        self._filter_scene_pairs_in_scratch()
        self._camera_view = _CameraView(config, robot, objects)
        if self._camera_view.plant.num_positions() != plant.num_positions():
            raise AssertionError("the camera's copy of the workcell does not match the simulated one")
        self.reset()  # nothing is in the scene until it is posed

    def reset(self) -> None:
        """Time 0, every object parked, the arm at the observation pose, open, at rest."""
        self.context.SetTime(0.0)
        self.wake(list(self.asleep))
        self._next_sleep_check = 0.0
        self._last_look.clear()
        self.park(self.objects)
        self.hold_arm(self.rest_pose, FINGERS_OPEN)
        self.simulator.Initialize()

    def _filter_scene_pairs_in_scratch(self) -> None:
        """In the planning context only the robot's distance to things matters: objects rest
        on the table and against each other, which would violate every minimum-distance
        constraint. Pairs among non-robot geometries are filtered there (not in simulation)."""
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        robot_bodies = {int(i) for i in self.plant.GetBodyIndices(self.panda)}
        scene = [gid for i in range(self.plant.num_bodies()) if i not in robot_bodies
                 for gid in self.plant.GetCollisionGeometriesForBody(self.plant.get_body(_body_index(i)))]
        sg_context = self.scene_graph.GetMyMutableContextFromRoot(self._scratch_root)
        self.scene_graph.collision_filter_manager(sg_context).Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(scene)))

    # -- robot ---------------------------------------------------------------------------
    def hold_arm(self, q_arm, finger: float) -> None:
        """Put the arm at q_arm (fingers at `finger` each) and hold it there by PD."""
        q = np.r_[q_arm, finger, finger]
        self.plant.SetPositions(self.plant_context, self.panda, q)
        self.plant.SetVelocities(self.plant_context, self.panda, np.zeros(len(q)))
        self.command(q_arm, np.zeros(len(q_arm)), finger)

    def command(self, q_arm, v_arm, finger: float) -> None:
        """Set the PD targets (arm joint positions and velocities, both fingers at `finger`) and
        feed the gravity torques of the current configuration forward."""
        self._command_state(np.r_[q_arm, finger, finger, v_arm, 0.0, 0.0])

    def _command_state(self, desired) -> None:
        """The PD targets as the plant's desired-state vector, and the gravity torques of the
        current configuration fed forward."""
        self.diagram.get_input_port(0).FixValue(self.context, desired)
        tau_g = self.plant.CalcGravityGeneralizedForces(self.plant_context)
        self.diagram.get_input_port(1).FixValue(self.context, -tau_g[self._panda_dofs])

    def arm_positions(self) -> np.ndarray:
        return self.plant.GetPositions(self.plant_context, self.panda)[:-2].copy()

    def finger_width(self) -> float:
        """Distance between the finger pads (m): the sum of the two finger joints."""
        q = self.plant.GetPositions(self.plant_context, self.panda)
        return float(q[-2] + q[-1])

    def hand_pose(self):
        return self.plant.EvalBodyPoseInWorld(self.plant_context, self.plant.GetBodyByName("panda_hand", self.panda))

    def tcp_pose(self):
        return self.plant.GetFrameByName("panda_hand_tcp", self.panda).CalcPoseInWorld(self.plant_context)

    def finger_pushback(self) -> float:
        """Upward contact force (N) on the two fingers, as the arm's joint torque sensing would
        feel it: large when the fingertips land on top of something instead of beside it."""
        if not hasattr(self, "_finger_bodies"):
            self._finger_bodies = {int(self.plant.GetBodyByName(n, self.panda).index()) for n in FINGER_BODIES}
            # The soft fingers (hydroelastic) touch objects through contact surfaces, not point
            # pairs: their geometries tell the finger side of each surface.
            self._finger_geometry_set = {g for finger in self._finger_geometries() for g in finger}
        finger_geometries = self._finger_geometry_set
        results = self.plant.get_contact_results_output_port().Eval(self.plant_context)
        up = 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            f = info.contact_force()  # on body B, in the world frame
            if int(info.bodyB_index()) in self._finger_bodies:
                up += f[2]
            elif int(info.bodyA_index()) in self._finger_bodies:
                up -= f[2]
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            f = info.F_Ac_W().translational()  # on the body of geometry M, in the world frame
            if surface.id_M() in finger_geometries:
                up += f[2]
            elif surface.id_N() in finger_geometries:
                up -= f[2]
        return float(up)

    def _finger_geometries(self) -> list:
        """Each finger's collision geometries (FINGER_BODIES' order), looked up once."""
        if not hasattr(self, "_finger_geometry_ids"):
            self._finger_geometry_ids = [
                self.plant.GetCollisionGeometriesForBody(self.plant.GetBodyByName(n, self.panda)) for n in FINGER_BODIES]
        return self._finger_geometry_ids

    def finger_gap(self, name: str) -> float:
        """How far (m) the object is from the farther of the two fingers: about zero or less
        while the jaw pinches it, more when only one finger touches it or neither does."""
        query = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        own = self.plant.GetCollisionGeometriesForBody(self.objects[name].body)
        gaps = []
        for finger in self._finger_geometries():
            nearest = np.inf
            for f in finger:
                for g in own:
                    try:
                        nearest = min(nearest, query.ComputeSignedDistancePairClosestPoints(f, g).distance)
                    except RuntimeError:  # a shape pair signed distance does not support
                        continue
            gaps.append(nearest)
        return float(max(gaps))

    def resting_on(self, name: str, gap: float = SUPPORT_GAP) -> list[str]:
        """The objects that rest on `name`: within `gap` of it where the contact normal is
        within SUPPORT_CONE of vertical, the other object above. Lifting `name` takes their
        support away (a box propped on a screwdriver's end falls flat when the screwdriver is
        lifted). Sleeping objects count too: the pair query ignores collision filters."""
        query = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        own = self.plant.GetCollisionGeometriesForBody(self.objects[name].body)
        tc, tr, _ = self._spheres_in_world([(self.objects[name].body, *self._object_spheres[name])])
        on_top = []
        for other in self.in_scene():
            if other == name:
                continue
            oc, orad, _ = self._spheres_in_world([(self.objects[other].body, *self._object_spheres[other])])
            if (np.linalg.norm(oc[:, None] - tc[None], axis=2) - orad[:, None] - tr[None]).min() > gap:
                continue  # their bounding spheres are apart: no contact
            if any(self._props(query, g, h, gap) for g in own
                   for h in self.plant.GetCollisionGeometriesForBody(self.objects[other].body)):
                on_top.append(other)
        return on_top

    def top_near(self, x: float, y: float, radius: float) -> float:
        """The highest point (m) of the objects on the table whose bounding spheres come within
        `radius` of the vertical line through (x, y); 0 where none does. Conservative: a
        sphere's top is at or above its object's."""
        names = self.in_scene()
        if not names:
            return 0.0
        c, r, _ = self._spheres_in_world([(self.objects[n].body, *self._object_spheres[n]) for n in names])
        near = np.hypot(c[:, 0] - x, c[:, 1] - y) - r < radius
        return float(np.max(c[near, 2] + r[near])) if near.any() else 0.0

    @staticmethod
    def _props(query, below, above, gap: float) -> bool:
        """Whether geometry `below` holds up geometry `above`: within `gap`, the normal from
        `above` towards `below` pointing down."""
        try:
            pair = query.ComputeSignedDistancePairClosestPoints(below, above)
        except RuntimeError:  # a shape pair signed distance does not support
            return False
        # nhat_BA_W points out of B towards A; the query may swap the two it was given.
        up = pair.nhat_BA_W[2] if pair.id_A == above else -pair.nhat_BA_W[2]  # from `below` to `above`
        return pair.distance <= gap and up >= np.cos(SUPPORT_CONE)

    def tcp_positions_along(self, q_arms) -> np.ndarray:
        """TCP positions (N x 3) for arm configurations, computed in the scratch context (the
        simulation is untouched): for drawing planned paths."""
        plant, ctx = self.plant, self.scratch_plant_context
        frame = plant.GetFrameByName("panda_hand_tcp", self.panda)
        saved = plant.GetPositions(ctx, self.panda).copy()
        out = []
        for q in q_arms:
            plant.SetPositions(ctx, self.panda, np.r_[q, saved[7:]])
            out.append(frame.CalcPoseInWorld(ctx).translation())
        plant.SetPositions(ctx, self.panda, saved)
        return np.array(out)

    def in_scene(self) -> list[str]:
        """Objects that are in the scene (not parked below the table)."""
        return [n for n in self.objects if n not in self._parked]

    # -- objects -------------------------------------------------------------------------
    def set_pose(self, name: str, pose) -> None:
        """Put an object in the scene at a PlanarPose (resting upright) or a full RigidTransform."""
        self._parked.discard(name)
        self.wake([name])
        self._last_look.pop(name, None)
        self._put(name, pose)

    def _put(self, name: str, pose: PlanarPose) -> None:
        h = self.objects[name]
        X = pose if hasattr(pose, "rotation") else planar_transform(pose)
        self.plant.SetFreeBodyPose(self.plant_context, h.body, X)
        self.plant.SetFreeBodySpatialVelocity(self.plant_context, h.body, _zero_velocity())

    def park(self, names) -> None:
        """Move objects out of the scene: below the table, apart, out of the camera's view."""
        names = list(names)
        self.wake(names)
        self._parked.update(names)
        self._repark()

    def _repark(self) -> None:
        # Parked bodies would fall for ever (ever faster, ever farther) and upset the contact
        # solver; they are put back in their slots, at rest, before every advance.
        for name in self._parked:
            i = self._slot[name]
            self._put(name, PlanarPose(0.0 + 0.25 * (i % 4), -0.6 + 0.25 * (i // 4), PARK_Z, 0.0))

    def pose(self, name: str):
        """The object's RigidTransform in the world (unit quaternion)."""
        return self.plant.EvalBodyPoseInWorld(self.plant_context, self.objects[name].body)

    def planar_pose(self, name: str) -> PlanarPose:
        X = self.pose(name)
        R = X.rotation().matrix()
        p = X.translation()
        return PlanarPose(float(p[0]), float(p[1]), float(p[2]), float(np.arctan2(R[1, 0], R[0, 0])))

    def centre_pose(self, name: str) -> PlanarPose:
        """Where the object's centre of mass is (world x, y, z; the yaw of its frame). Where an
        object is, for the in-bin test: its frame's origin lies on its underside (the model
        frame rests on the table), so an object lying on its side has its origin off its body,
        and a screwdriver rolled onto its side against the bin's wall, inside the bin, had its
        origin 1 mm past the wall (16-20 selective episode 6 at db84833)."""
        X = self.pose(name)
        p = X @ self.objects[name].body.CalcCenterOfMassInBodyFrame(self.plant_context)
        R = X.rotation().matrix()
        return PlanarPose(float(p[0]), float(p[1]), float(p[2]), float(np.arctan2(R[1, 0], R[0, 0])))

    def tilt(self, name: str) -> float:
        """Angle (rad) between the object's z axis and world z: 0 when resting upright."""
        R = self.pose(name).rotation().matrix()
        return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))

    # -- time ----------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        self._repark()
        end = self.context.get_time() + duration
        while True:
            now = self.context.get_time()
            if self.sleeping_enabled:
                if now >= self._next_sleep_check:
                    self._sleep_resting()
                    self._next_sleep_check = now + SLEEP_CHECK
                self._wake_near_movers()
            if now >= end - 1e-9:
                break
            # While something sleeps, look for movers near it every WAKE_CHECK.
            self.simulator.AdvanceTo(min(end, now + WAKE_CHECK) if self.asleep else end)
        # An object that fell off the table lies on the floor: take it out of the scene (it
        # would otherwise fall for ever and, in the end, overflow the simulation).
        fallen = [n for n in self.objects if n not in self._parked and self.pose(n).translation()[2] < FLOOR_Z]
        if fallen:
            self.park(fallen)

    # -- sleeping ------------------------------------------------------------------------
    def wake(self, names) -> None:
        woken = [n for n in names if n in self.asleep]
        for name in woken:
            self.objects[name].body.Unlock(self.plant_context)
            self.asleep.discard(name)
        if woken:
            self._filter_sleepers()

    def _filter_sleepers(self) -> None:
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        manager = self.scene_graph.collision_filter_manager(self.scene_graph.GetMyMutableContextFromRoot(self.context))
        if self._sleep_filter is not None:
            manager.RemoveDeclaration(self._sleep_filter)
            self._sleep_filter = None
        if self.asleep:
            ids = list(self._fixed_geometries) + [g for n in self.asleep
                                                  for g in self.plant.GetCollisionGeometriesForBody(self.objects[n].body)]
            self._sleep_filter = manager.ApplyTransient(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))

    def _speed(self, name: str) -> float:
        """Translational speed (m/s) of an object's body."""
        return float(np.linalg.norm(self.plant.EvalBodySpatialVelocityInWorld(
            self.plant_context, self.objects[name].body).translational()))

    def _spheres_in_world(self, entries):
        """[(body, centres in its frame, radii)] -> (centres in the world (N x 3), radii (N),
        the index into `entries` of each sphere's body)."""
        R, p = [], []
        for body, _, _ in entries:
            X = self.plant.EvalBodyPoseInWorld(self.plant_context, body)
            R.append(X.rotation().matrix())
            p.append(X.translation())
        owner = np.repeat(np.arange(len(entries)), [len(r) for _, _, r in entries])
        centres = np.concatenate([c for _, c, _ in entries])
        return (np.einsum("nij,nj->ni", np.array(R)[owner], centres) + np.array(p)[owner],
                np.concatenate([r for _, _, r in entries]), owner)

    def _near(self, names, distance: float) -> set:
        """Those of `names` whose bounding spheres come within `distance` of a mover's: the
        robot's, or an awake object's that moves faster than MOVING_SPEED."""
        names = list(names)
        if not names:
            return set()
        movers = self._robot_spheres + [
            (self.objects[n].body, *self._object_spheres[n]) for n in self.objects
            if n not in self._parked and n not in self.asleep and self._speed(n) > MOVING_SPEED]
        mc, mr, _ = self._spheres_in_world(movers)
        tc, tr, owner = self._spheres_in_world([(self.objects[n].body, *self._object_spheres[n]) for n in names])
        gap = (np.linalg.norm(tc[:, None, :] - mc[None], axis=2) - mr[None]).min(axis=1) - tr
        return {names[i] for i in np.unique(owner[gap < distance])}

    def _wake_near_movers(self) -> None:
        if self.asleep:
            self.wake(self._near(sorted(self.asleep), WAKE_DISTANCE))

    def _sleep_resting(self) -> None:
        awake = [n for n in self.objects if n not in self._parked and n not in self.asleep]
        poses = {n: self.pose(n) for n in awake}
        resting = []
        for n, X in poses.items():
            last = self._last_look.get(n)
            if last is not None and np.linalg.norm(X.translation() - last.translation()) < REST_SHIFT and \
                    last.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle() < REST_TURN:
                resting.append(n)
        self._last_look = poses
        if not resting:
            return
        near = self._near(resting, SLEEP_DISTANCE)
        sleepers = [n for n in resting if n not in near]
        for name in sleepers:
            self.objects[name].body.Lock(self.plant_context)
            self.asleep.add(name)
        if sleepers:
            self._filter_sleepers()

    def max_speed(self, names) -> float:
        return max((self._speed(n) for n in names), default=0.0)

    # -- snapshots -----------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The world's state between actions, as JSON: the robot's joint positions and PD
        command, and the pose of every object in the scene (parked ones are left out). Taken
        when everything has come to rest, so velocities are not kept; `restore` sets them to
        zero. Positions are rounded to a micrometre, orientations to 1e-7."""
        command = self.diagram.get_input_port(0).Eval(self.context)
        objects = {}
        for name in sorted(self.in_scene()):
            X = self.pose(name)
            q = X.rotation().ToQuaternion()
            objects[name] = [round(float(v), 6) for v in X.translation()] + \
                [round(float(v), 7) for v in (q.w(), q.x(), q.y(), q.z())]
        return {"time": round(float(self.context.get_time()), 6),
                "robot": [round(float(v), 7) for v in self.plant.GetPositions(self.plant_context, self.panda)],
                "command": [round(float(v), 7) for v in command],
                "objects": objects}

    def restore(self, snapshot: dict) -> None:
        """Put the world back into a `snapshot`'s state, at rest: the objects it names where
        they were, every other object parked, the robot where it was and commanded as it was
        (a closed jaw keeps squeezing what it held)."""
        from pydrake.common.eigen_geometry import Quaternion
        from pydrake.math import RigidTransform

        unknown = sorted(set(snapshot["objects"]) - set(self.objects))
        if unknown:
            raise ValueError(f"the snapshot has objects this world does not: {unknown}")
        self.wake(list(self.asleep))
        self._last_look.clear()
        self._next_sleep_check = snapshot["time"]
        self.context.SetTime(snapshot["time"])
        self.park([n for n in self.objects if n not in snapshot["objects"]])
        for name, (x, y, z, qw, qx, qy, qz) in snapshot["objects"].items():
            q = np.array([qw, qx, qy, qz])
            self.set_pose(name, RigidTransform(Quaternion(q / np.linalg.norm(q)), [x, y, z]))
        robot = np.asarray(snapshot["robot"], float)
        self.plant.SetPositions(self.plant_context, self.panda, robot)
        self.plant.SetVelocities(self.plant_context, self.panda, np.zeros(len(robot)))
        self._command_state(np.asarray(snapshot["command"], float))
        self.simulator.Initialize()

    # -- contact -------------------------------------------------------------------------
    def deepest_penetration(self) -> float:
        """Depth (m) of the deepest contact between any two geometries (but two sleeping
        objects, or a sleeping object and the table or bin: those pairs are filtered)."""
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context))
        pairs = query.ComputePointPairPenetration()
        return float(max((pp.depth for pp in pairs), default=0.0))

    # -- camera --------------------------------------------------------------------------
    def render(self) -> Observation:
        rgba, depth, label = self._camera_view.render(self.plant.GetPositions(self.plant_context))
        # Drake writes +inf beyond the far clip and 0 nearer than the near clip: both "no data".
        depth[~np.isfinite(depth)] = 0.0
        return Observation(rgb=np.array(rgba[:, :, :3], dtype=np.uint8), depth=depth.astype(np.float32),
                           label=label, K=intrinsics_matrix(self.config),
                           X_WC=camera_pose(self.config).GetAsMatrix4(), time=self.context.get_time())


def _bounding_spheres(plant, scene_graph, body):
    """(centres in the body frame (N x 3), radii (N)): a sphere about each collision geometry's
    oriented bounding box."""
    inspector = scene_graph.model_inspector()
    centres, radii = [], []
    for g in plant.GetCollisionGeometriesForBody(body):
        obb = inspector.GetObbInGeometryFrame(g)
        X_BG = inspector.GetPoseInFrame(g)
        centres.append(X_BG.multiply(obb.pose().translation()))
        radii.append(float(np.linalg.norm(obb.half_width())))
    return np.array(centres).reshape(-1, 3), np.array(radii)


def _body_index(i: int):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(i)


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))
