"""The built-in object library: everyday objects modelled on the YCB set.

Dimensions and masses follow the YCB Object and Model Set's published table (Calli et al.,
"Benchmarking in Manipulation Research: The YCB Object and Model Set", IEEE Robotics &
Automation Magazine 2015, Table I), rounded to the millimetre and gram. Each object is
modelled in the resting pose it takes on a table and that a top-down parallel jaw (8 cm
opening) can grasp: a box stands on the face that leaves a side under 8 cm, fruit rests on
a small flat so it does not roll away, the mug and the bowl are hollow (grasped at the rim).

Each object is a few parts: a trimesh mesh for its look (one colour per part, so every
object looks different) and a primitive or convex collision shape per part. The SDF and
meshes are written once into the user cache (keyed by a hash of these definitions).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tamp_rearr.assets.cache import cache_root, private_build_dir, publish
from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.sim.footprint import convex_hull

LIBRARY_VERSION = 3


@dataclass(frozen=True)
class Part:
    """One piece of an object. kind: box (size = lx, ly, lz), cylinder (radius, length),
    capsule (radius, length), hexprism (circumradius, length: a six-sided handle), ellipsoid
    (rx, ry, rz; cut flat at `flat` below its centre).
    The part's own z axis is the cylinder/capsule axis; xyz, rpy place it in the model frame."""

    kind: str
    size: tuple
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    rgba: tuple = (0.8, 0.8, 0.8, 1.0)
    flat: float = 0.0


@dataclass(frozen=True)
class ObjectDef:
    name: str
    ycb_id: str
    mass: float
    parts: tuple
    symmetry: int
    split: str
    hollow: bool = False


def _box(lx, ly, lz, rgba, z0=0.0, **kw):
    return Part("box", (lx, ly, lz), xyz=(kw.pop("x", 0.0), kw.pop("y", 0.0), z0 + lz / 2), rgba=rgba, **kw)


def _upright_cylinder(d, h, rgba, z0=0.0):
    return Part("cylinder", (d / 2, h), xyz=(0.0, 0.0, z0 + h / 2), rgba=rgba)


def _lying(kind, d, length, rgba, x=0.0):
    """A cylinder, capsule or six-sided prism lying along the model x axis, on the table (a
    prism rests on a flat: its across-flats height is d * cos(30 deg))."""
    rest = d / 2 * (math.cos(math.pi / 6) if kind == "hexprism" else 1.0)
    return Part(kind, (d / 2, length), xyz=(x, 0.0, rest), rpy=(0.0, math.pi / 2, 0.0), rgba=rgba)


def _fruit(dx, dy, dz, rgba, flat_frac=0.7):
    """An ellipsoid with a small flat underneath, so it rests instead of rolling."""
    flat = flat_frac * dz / 2
    return Part("ellipsoid", (dx / 2, dy / 2, dz / 2), xyz=(0.0, 0.0, flat), rgba=rgba, flat=flat)


def _ring(outer_d, height, wall, rgba, segments=12, flare=0.0, z0=0.0):
    """A hollow round wall made of `segments` boxes (tilted outwards by `flare` rad)."""
    parts = []
    r = outer_d / 2 - wall / 2
    chord = 2 * r * math.tan(math.pi / segments) + wall
    for i in range(segments):
        a = 2 * math.pi * i / segments
        parts.append(Part("box", (wall, chord, height),
                          xyz=(r * math.cos(a), r * math.sin(a), z0 + height / 2),
                          rpy=(0.0, -flare, a), rgba=rgba))
    return parts


RED, WHITE, YELLOW = (0.80, 0.10, 0.10, 1), (0.92, 0.92, 0.90, 1), (0.95, 0.80, 0.10, 1)

BUILTIN: tuple[ObjectDef, ...] = (
    # Boxes.
    # No two parts share a visible face: coplanar faces z-fight in the renderer, and the colour
    # the camera sees then flickers with the pose (a potted meat can's lid showed blue stripes
    # in one image and none in the next, and the goal matching lost it).
    ObjectDef("sugar_box", "004", 0.514, (_box(0.175, 0.038, 0.089, (0.95, 0.95, 0.75, 1)),
                                          _box(0.176, 0.039, 0.030, (0.20, 0.35, 0.80, 1), z0=0.030)), 2, "train"),
    ObjectDef("pudding_box", "008", 0.187, (_box(0.110, 0.035, 0.089, (0.45, 0.25, 0.12, 1)),
                                            _box(0.040, 0.036, 0.040, (0.95, 0.85, 0.60, 1), z0=0.025)), 2, "test"),
    ObjectDef("gelatin_box", "009", 0.097, (_box(0.085, 0.073, 0.028, (0.90, 0.20, 0.45, 1)),
                                            _box(0.040, 0.074, 0.029, (0.98, 0.98, 0.98, 1))), 2, "train"),
    ObjectDef("potted_meat_can", "010", 0.370, (_box(0.097, 0.050, 0.0815, (0.15, 0.25, 0.60, 1)),
                                                _box(0.098, 0.051, 0.012, (0.85, 0.85, 0.88, 1), z0=0.070)), 2, "train"),
    ObjectDef("foam_brick", "061", 0.028, (_box(0.075, 0.050, 0.050, (0.85, 0.30, 0.20, 1)),), 2, "train"),
    ObjectDef("rubiks_cube", "077", 0.095, (_box(0.057, 0.057, 0.057, (0.10, 0.60, 0.20, 1)),
                                            _box(0.058, 0.020, 0.058, (0.98, 0.55, 0.05, 1))), 4, "train"),
    # Cans, cups and bottles.
    ObjectDef("tomato_soup_can", "005", 0.349, (_upright_cylinder(0.066, 0.101, RED),
                                                _upright_cylinder(0.067, 0.040, WHITE, z0=0.050)), 0, "train"),
    ObjectDef("mustard_bottle", "006", 0.603, (_box(0.085, 0.050, 0.150, YELLOW),
                                               _upright_cylinder(0.030, 0.025, (0.95, 0.55, 0.10, 1), z0=0.150)),
              2, "train"),
    ObjectDef("cup_a", "065-a", 0.013, (_upright_cylinder(0.055, 0.060, (0.95, 0.45, 0.10, 1)),), 0, "train"),
    ObjectDef("cup_d", "065-d", 0.023, (_upright_cylinder(0.070, 0.066, (0.30, 0.70, 0.90, 1)),), 0, "test"),
    # The cap's clip (a small flat bar on its side) keeps the marker from rolling.
    ObjectDef("large_marker", "040", 0.016, (_lying("cylinder", 0.018, 0.121, (0.05, 0.05, 0.05, 1)),
                                             _lying("cylinder", 0.019, 0.030, (0.10, 0.30, 0.90, 1), x=0.045),
                                             Part("box", (0.030, 0.004, 0.0090), xyz=(0.040, 0.0105, 0.0045),
                                                  rgba=(0.10, 0.30, 0.90, 1))),
              2, "train"),
    # Fruit.
    ObjectDef("apple", "013", 0.068, (_fruit(0.075, 0.075, 0.070, (0.75, 0.05, 0.10, 1)),), 0, "train"),
    ObjectDef("lemon", "014", 0.029, (_fruit(0.068, 0.054, 0.054, (0.98, 0.92, 0.20, 1)),), 2, "train"),
    ObjectDef("peach", "015", 0.033, (_fruit(0.059, 0.059, 0.057, (0.98, 0.60, 0.40, 1)),), 0, "test"),
    # Standing on its base, its neck up (lying on its side it would roll).
    ObjectDef("pear", "016", 0.049, (_fruit(0.066, 0.066, 0.066, (0.65, 0.80, 0.25, 1)),
                                     Part("ellipsoid", (0.019, 0.019, 0.030), xyz=(0.004, 0.0, 0.066),
                                          rgba=(0.55, 0.70, 0.20, 1))), 1, "train"),
    ObjectDef("orange", "017", 0.047, (_fruit(0.073, 0.073, 0.070, (0.98, 0.50, 0.05, 1)),), 0, "train"),
    ObjectDef("plum", "018", 0.025, (_fruit(0.052, 0.052, 0.050, (0.40, 0.10, 0.35, 1)),), 0, "test"),
    ObjectDef("strawberry", "012", 0.018, (_fruit(0.055, 0.044, 0.044, (0.90, 0.10, 0.15, 1)),
                                           Part("ellipsoid", (0.008, 0.016, 0.016), xyz=(-0.027, 0.0, 0.020),
                                                rgba=(0.20, 0.60, 0.15, 1))), 1, "train"),
    ObjectDef("banana", "011", 0.066, tuple(
        Part("capsule", (0.018, 0.055), xyz=(0.065 * math.sin(a), 0.065 * (1 - math.cos(a)) - 0.02, 0.018),
             rpy=(0.0, math.pi / 2, a), rgba=(0.98, 0.85, 0.20, 1)) for a in (-0.7, 0.0, 0.7)), 1, "train"),
    # Tools.
    ObjectDef("phillips_screwdriver", "043", 0.097, (
        _lying("hexprism", 0.031, 0.090, (0.10, 0.20, 0.80, 1), x=-0.0625),
        Part("cylinder", (0.004, 0.125), xyz=(0.045, 0.0, 0.0134), rpy=(0.0, math.pi / 2, 0.0),
             rgba=(0.7, 0.7, 0.7, 1))), 1, "train"),
    ObjectDef("flat_screwdriver", "044", 0.098, (
        _lying("hexprism", 0.031, 0.090, (0.85, 0.10, 0.10, 1), x=-0.0625),
        Part("box", (0.125, 0.008, 0.003), xyz=(0.045, 0.0, 0.0134), rgba=(0.7, 0.7, 0.7, 1))), 1, "test"),
    # Kitchen: hollow, so they are modelled as rings of wall segments on a base.
    ObjectDef("mug", "025", 0.118, tuple(
        _ring(0.080, 0.082, 0.006, (0.20, 0.45, 0.85, 1))
        + [_upright_cylinder(0.074, 0.006, (0.20, 0.45, 0.85, 1)),
           _box(0.025, 0.012, 0.055, (0.15, 0.35, 0.70, 1), x=0.050, z0=0.015)]), 1, "test", hollow=True),
    ObjectDef("bowl", "024", 0.147, tuple(
        _ring(0.159, 0.053, 0.006, (0.85, 0.20, 0.20, 1), segments=16, flare=0.35)
        + [_upright_cylinder(0.100, 0.006, (0.85, 0.20, 0.20, 1))]), 0, "train", hollow=True),
)


def _part_mesh(part: Part):
    import trimesh
    from trimesh.transformations import euler_matrix

    if part.kind == "box":
        mesh = trimesh.creation.box(extents=part.size)
    elif part.kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=part.size[0], height=part.size[1], sections=32)
    elif part.kind == "hexprism":  # a tool handle: six flats, so it does not roll
        mesh = trimesh.creation.cylinder(radius=part.size[0], height=part.size[1], sections=6)
        # Turned 30 degrees about its axis so that, lying down, it rests on a flat.
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 6, [0, 0, 1]))
    elif part.kind == "capsule":
        mesh = trimesh.creation.capsule(height=part.size[1], radius=part.size[0], count=[16, 16])
    elif part.kind == "ellipsoid":
        mesh = trimesh.creation.icosphere(subdivisions=3)
        mesh.apply_scale(part.size)
        if part.flat > 0:
            # Press the bottom flat (no boolean ops needed: trimesh's slicing wants shapely).
            vertices = mesh.vertices.copy()
            vertices[:, 2] = np.maximum(vertices[:, 2], -part.flat)
            mesh = trimesh.Trimesh(vertices, mesh.faces, process=True)
    else:
        raise ValueError(f"unknown part kind {part.kind!r}")
    T = euler_matrix(*part.rpy, axes="sxyz")
    T[:3, 3] = part.xyz
    mesh.apply_transform(T)
    return mesh


def _rgba(values) -> str:
    return " ".join(f"{v:.3f}" for v in values)


def _pose(part: Part) -> str:
    return " ".join(f"{v:.6f}" for v in (*part.xyz, *part.rpy))


def _collision_xml(part: Part, index: int, mesh_file: str) -> str:
    if part.kind == "box":
        shape = f"<box><size>{_rgba(part.size)}</size></box>"
        pose = _pose(part)
    elif part.kind in ("cylinder", "capsule"):
        shape = (f"<{part.kind}><radius>{part.size[0]:.6f}</radius>"
                 f"<length>{part.size[1]:.6f}</length></{part.kind}>")
        pose = _pose(part)
    else:  # the convex hull of the (already placed) part mesh
        shape = f"<mesh><uri>{mesh_file}</uri><drake:declare_convex/></mesh>"
        pose = "0 0 0 0 0 0"
    return (f"<collision name='c{index}'><pose>{pose}</pose><geometry>{shape}</geometry>"
            "<surface><friction><ode><mu>0.8</mu><mu2>0.8</mu2></ode></friction></surface></collision>")


def _write_object(obj: ObjectDef, folder: Path) -> dict:
    import trimesh

    meshes = [_part_mesh(p) for p in obj.parts]
    visuals, collisions = [], []
    for i, (part, mesh) in enumerate(zip(obj.parts, meshes)):
        mesh_file = f"{obj.name}_part{i}.obj"
        mesh.export(folder / mesh_file, include_normals=True)  # VTK needs normals
        visuals.append(
            f"<visual name='v{i}'><geometry><mesh><uri>{mesh_file}</uri></mesh></geometry>"
            f"<material><diffuse>{_rgba(part.rgba)}</diffuse></material></visual>")
        collisions.append(_collision_xml(part, i, mesh_file))
    # Inertia of the convex hull of all parts, scaled to the real mass: the hull is a fair
    # stand-in for the solid objects and only slightly overstates hollow ones.
    hull = trimesh.util.concatenate(meshes).convex_hull
    # Centre of mass from the parts' own volumes (a screwdriver's weight is in its handle,
    # not at the middle of its hull); rotational inertia from the hull, scaled to the mass.
    if obj.hollow:
        com = hull.center_mass
    else:
        volumes = np.array([max(m.convex_hull.volume, 1e-12) for m in meshes])
        com = (np.array([m.convex_hull.center_mass for m in meshes]) * volumes[:, None]).sum(0) / volumes.sum()
    inertia = hull.moment_inertia * (obj.mass / hull.mass)
    ixx, iyy, izz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
    ixy, ixz, iyz = inertia[0, 1], inertia[0, 2], inertia[1, 2]
    sdf = (
        "<?xml version='1.0'?>\n<sdf version='1.7' xmlns:drake='http://drake.mit.edu'>"
        f"<model name='{obj.name}'><link name='{obj.name}'>"
        f"<inertial><pose>{com[0]:.6f} {com[1]:.6f} {com[2]:.6f} 0 0 0</pose><mass>{obj.mass}</mass>"
        f"<inertia><ixx>{ixx:.3e}</ixx><ixy>{ixy:.3e}</ixy><ixz>{ixz:.3e}</ixz>"
        f"<iyy>{iyy:.3e}</iyy><iyz>{iyz:.3e}</iyz><izz>{izz:.3e}</izz></inertia></inertial>"
        + "".join(visuals) + "".join(collisions) + "</link></model></sdf>\n")
    (folder / f"{obj.name}.sdf").write_text(sdf)
    vertices = np.vstack([m.vertices for m in meshes])
    return {"footprint": convex_hull(vertices[:, :2]).tolist(), "com": [float(c) for c in com],
            "bottom_z": float(vertices[:, 2].min()), "height": float(np.ptp(vertices[:, 2]))}


def _library_key() -> str:
    text = json.dumps([asdict(o) for o in BUILTIN], sort_keys=True) + f"v{LIBRARY_VERSION}"
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def builtin_library(cache: Path | None = None) -> dict[str, ObjectModel]:
    """All built-in objects by name, generating their files on first use."""
    folder = (cache or cache_root()) / f"objects-{_library_key()}"
    index_file = folder / "index.json"
    index = None
    if index_file.is_file():
        try:
            index = json.loads(index_file.read_text())
        except ValueError:
            index = None
    if index is None or set(index) != {o.name for o in BUILTIN}:
        tmp = private_build_dir(folder)
        index = {o.name: _write_object(o, tmp) for o in BUILTIN}
        (tmp / "index.json").write_text(json.dumps(index))
        publish(tmp, folder, replace=folder.exists())
    return {
        o.name: ObjectModel(name=o.name, sdf=folder / f"{o.name}.sdf", mass=o.mass,
                            footprint=np.array(index[o.name]["footprint"]),
                            bottom_z=index[o.name]["bottom_z"], height=index[o.name]["height"],
                            symmetry=o.symmetry, split=o.split, source=f"builtin (YCB {o.ycb_id})",
                            hollow=o.hollow, com=tuple(index[o.name]["com"]))
        for o in BUILTIN
    }
