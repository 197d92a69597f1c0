"""The Franka Panda arm and hand, converted once from the `example-robot-data` package.

Drake cannot read the package's Collada (.dae) visual meshes and must not download
`drake_models`, so the URDF is rewritten to point at OBJ copies of every mesh, made with
trimesh and kept in the user cache, keyed by the package version and by `CONVERTER_VERSION`
(bump it when the rewrite below changes). Self-collision filters come from the package's
own SRDF (`disable_collisions` pairs): without them neighbouring link hulls overlap and
every minimum-distance constraint is violated.
"""

from __future__ import annotations

import importlib.metadata
import json
import re
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tamp_rearr.assets.cache import cache_root, private_build_dir, publish
from tamp_rearr.errors import AssetError

CONVERTER_VERSION = 9
# Visual meshes are decimated to this many triangles per link: the package's 20 000-triangle
# links made a 48 MB Meshcat replay and slowed every rendered frame; 5000 look the same.
VISUAL_FACES = 5000
PACKAGE = "example-robot-data"
PACKAGE_PREFIX = "package://example-robot-data/robots/panda_description/"

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HAND_BODY = "panda_hand"
FINGER_BODIES = ("panda_leftfinger", "panda_rightfinger")
# panda_hand_tcp sits this far along the hand's z axis (URDF joint panda_hand_tcp_joint).
TCP_OFFSET = 0.1034
# Each finger travels 0..0.04 m, so the jaw opens to 0.08 m at most.
MAX_FINGER_WIDTH = 0.08

# Link colours: the .dae materials are lost in conversion.
_LINK_RGBA = {
    "panda_hand": "0.15 0.15 0.15 1",
    "panda_leftfinger": "0.2 0.2 0.2 1",
    "panda_rightfinger": "0.2 0.2 0.2 1",
    "panda_link7": "0.2 0.2 0.2 1",
}
_DEFAULT_RGBA = "0.92 0.92 0.92 1"


@dataclass(frozen=True)
class PandaFiles:
    urdf: Path
    srdf: Path
    version: str


def _package_dir() -> tuple[Path, str]:
    try:
        dist = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError as exc:
        raise AssetError(
            f"the Panda model comes from the '{PACKAGE}' Python package, which is not "
            f"installed; install it with: pip install {PACKAGE}"
        ) from exc
    root = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description"))
    if not (root / "urdf" / "panda.urdf").is_file():
        raise AssetError(f"{PACKAGE} {dist.version} has no panda_description/urdf/panda.urdf under {root}")
    return root, dist.version


def panda_files(cache: Path | None = None) -> PandaFiles:
    """Converted Panda URDF and SRDF, building them if missing or stale."""
    source, version = _package_dir()
    out = (cache or cache_root()) / f"panda-erd{version}-c{CONVERTER_VERSION}"
    stamp = out / "stamp.json"
    want = {"package": PACKAGE, "version": version, "converter": CONVERTER_VERSION}
    if stamp.is_file():
        try:
            if json.loads(stamp.read_text()) == want and (out / "panda.urdf").is_file():
                return PandaFiles(out / "panda.urdf", out / "panda.srdf", version)
        except (OSError, ValueError):
            pass  # a corrupt stamp means a rebuild
    _convert(source, out, json.dumps(want), replace=out.exists())
    return PandaFiles(out / "panda.urdf", out / "panda.srdf", version)


def _convert(source: Path, out: Path, stamp: str, replace: bool) -> None:
    import trimesh  # only needed on the first build

    tmp = private_build_dir(out)
    (tmp / "meshes").mkdir()
    tree = ET.parse(source / "urdf" / "panda.urdf")
    root = tree.getroot()
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        if not uri.startswith(PACKAGE_PREFIX):
            raise AssetError(f"{source / 'urdf/panda.urdf'}: unexpected mesh URI {uri!r}")
        rel = uri[len(PACKAGE_PREFIX):]
        src = source / rel
        dst = tmp / "meshes" / (rel.replace("/", "_").rsplit(".", 1)[0] + ".obj")
        try:
            loaded = trimesh.load(src, force="mesh")
        except Exception as exc:  # trimesh raises many types for bad files
            raise AssetError(f"could not convert Panda mesh {src}: {exc}") from exc
        if "/visual/" in f"/{rel}" and len(loaded.faces) > VISUAL_FACES:
            # The Collada meshes are triangle soups (every face has its own vertices): weld them
            # first, or the decimation tears the surface into speckles.
            loaded.merge_vertices()
            loaded = loaded.simplify_quadric_decimation(face_count=VISUAL_FACES)
            loaded.fix_normals()
        # Normals: VTK refuses OBJ without them. No texture: the URDF material gives the colour.
        loaded.export(dst, include_normals=True, include_texture=False, digits=6)
        mesh.set("filename", f"meshes/{dst.name}")  # relative: the folder is renamed below
    for link in root.iter("link"):
        rgba = _LINK_RGBA.get(link.get("name"), _DEFAULT_RGBA)
        for visual in link.iter("visual"):
            if visual.find("material") is None:
                material = ET.SubElement(visual, "material", name=f"{link.get('name')}_mat")
                ET.SubElement(material, "color", rgba=rgba)
    for link in root.iter("link"):
        if link.get("name") in FINGER_BODIES:
            _split_fingertip_pad(link)
    for joint in root.iter("joint"):
        # Drake ignores these tags with a warning each; drop them to keep logs readable.
        for tag in ("safety_controller", "mimic"):
            for child in joint.findall(tag):
                joint.remove(child)
    tree.write(tmp / "panda.urdf")
    shutil.copy(source / "srdf" / "panda.srdf", tmp / "panda.srdf")
    (tmp / "stamp.json").write_text(stamp)  # inside the build: the entry appears complete or not at all
    publish(tmp, out, replace=replace)


def _split_fingertip_pad(link) -> None:
    """Replace the fingertip's pad box by four boxes filling the same volume. Point contact
    gives one contact point per pair of geometries: with one pad box per finger, a held
    object touches the jaw at two points and turns freely about the line through them;
    four pads per finger give four points and hold it."""
    for collision in link.findall("collision"):
        box = collision.find("geometry/box")
        origin = collision.find("origin")
        if box is None or origin is None:
            continue
        x, y, z = (float(v) for v in origin.get("xyz").split())
        if abs(z - 45.25e-3) > 1e-4:
            continue  # not the fingertip pad
        sx, sy, sz = (float(v) for v in box.get("size").split())
        link.remove(collision)
        for dx in (-sx / 4, sx / 4):
            for dz in (-sz / 4, sz / 4):
                piece = ET.SubElement(link, "collision")
                ET.SubElement(piece, "origin", rpy=origin.get("rpy", "0 0 0"), xyz=f"{x + dx} {y} {z + dz}")
                geometry = ET.SubElement(piece, "geometry")
                ET.SubElement(geometry, "box", size=f"{sx / 2 * 0.96} {sy} {sz / 2 * 0.96}")


def disabled_collision_pairs(srdf: Path) -> list[tuple[str, str]]:
    """Link pairs that the SRDF declares as never (or always harmlessly) in contact."""
    text = srdf.read_text()
    return re.findall(r'<disable_collisions\s+link1="([^"]+)"\s+link2="([^"]+)"', text)


@dataclass(frozen=True)
class PandaGains:
    """Joint PD gains of the simulated actuators (drake-notes: these grasp a 0.3 kg box)."""

    arm_kp: float = 1.0e5
    arm_kd: float = 2.0e3
    arm_effort: float = 200.0
    finger_kp: float = 2000.0
    finger_kd: float = 20.0
    finger_effort: float = 100.0


def add_panda(plant, X_WBase=None, gains: PandaGains = PandaGains()):
    """Parse the Panda into `plant`, weld its base, add PD actuators; call before Finalize().

    Gravity acts on the robot as on everything else; the world feeds the gravity torques
    forward to the actuators (as the real Panda's controller does), so the PD loop only
    corrects tracking errors. (Switching gravity off for the robot's model instance instead
    made Drake's SAP solver fail to converge moments after the hand let go of an object.)
    """
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import PdControllerGains

    from tamp_rearr.assets.object_folder import make_parser

    files = panda_files()
    (model,) = make_parser(plant).AddModels(str(files.urdf))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", model),
                     X_WBase if X_WBase is not None else RigidTransform())
    for joint_name in ARM_JOINTS + FINGER_JOINTS:
        joint = plant.GetJointByName(joint_name, model)
        is_arm = joint_name in ARM_JOINTS
        actuator = plant.AddJointActuator(f"{joint_name}_act", joint,
                                          gains.arm_effort if is_arm else gains.finger_effort)
        actuator.set_controller_gains(PdControllerGains(
            p=gains.arm_kp if is_arm else gains.finger_kp,
            d=gains.arm_kd if is_arm else gains.finger_kd))
    return model


def filter_self_collisions(plant, scene_graph, model) -> int:
    """Apply the SRDF's disabled pairs; returns how many pairs were filtered."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    files = panda_files()
    manager = scene_graph.collision_filter_manager()
    count = 0
    for a, b in disabled_collision_pairs(files.srdf):
        if not (plant.HasBodyNamed(a, model) and plant.HasBodyNamed(b, model)):
            continue  # the gantry hand has the hand's links only
        ga = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(a, model))
        gb = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(b, model))
        if ga and gb:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(ga), GeometrySet(gb)))
            count += 1
    return count


# A configuration with the arm folded up and swung away from the camera's view.
Q_OBSERVE = np.array([-1.57, -0.6, 0.0, -2.6, 0.0, 2.0, 0.785])
# A ready configuration above the workspace, the seed for top-down IK.
Q_READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
FINGERS_OPEN = 0.04
