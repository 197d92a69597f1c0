"""Any folder of SDF/URDF object models as an object set.

Each file must hold one model with one body that has collision geometry. Files that refer
to `package://NAME/...` resolve when the folder (or a folder above it) holds that package's
`package.xml`; such packages are registered locally so nothing is downloaded.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.errors import AssetError
from tamp_rearr.sim.footprint import convex_hull

MODEL_SUFFIXES = (".sdf", ".urdf")


def local_packages(folder: Path) -> tuple[tuple[str, str], ...]:
    """(name, path) of every package.xml in `folder` or its ancestors."""
    found = []
    for candidate in [folder, *folder.parents]:
        manifest = candidate / "package.xml"
        if manifest.is_file():
            match = re.search(r"<name>\s*([^<\s]+)\s*</name>", manifest.read_text(errors="replace"))
            if match:
                found.append((match.group(1), str(candidate)))
    return tuple(found)


def make_parser(plant, packages=()):
    """A Drake Parser whose PackageMap resolves `packages` locally, never remotely.

    Drake's default map registers `drake_models` as a remote (downloaded on first use) and,
    when DRAKE_ALLOW_NETWORK forbids downloads (as in our tests), refuses to even construct
    that map unless the archive is already in its download cache. Registering a remote
    downloads nothing, so the variable is lifted for the constructor alone; the remote entry
    is then removed, and any later lookup of a package we did not provide fails at once."""
    from pydrake.multibody.parsing import Parser

    saved = os.environ.pop("DRAKE_ALLOW_NETWORK", None)
    try:
        parser = Parser(plant)
    finally:
        if saved is not None:
            os.environ["DRAKE_ALLOW_NETWORK"] = saved
    parser.SetAutoRenaming(True)
    package_map = parser.package_map()
    if package_map.Contains("drake_models"):
        package_map.Remove("drake_models")
    for name, path in packages:
        if package_map.Contains(name):
            package_map.Remove(name)
        package_map.Add(name, path)
    return parser


def _shape_points(shape) -> np.ndarray:
    """Points on the surface of a Drake shape, in its own frame (enough for a hull)."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere

    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if isinstance(shape, Box):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return signs * np.array([shape.width(), shape.depth(), shape.height()]) / 2
    if isinstance(shape, Sphere):
        shape_r = shape.radius()
        return np.vstack([np.c_[ring * shape_r, np.zeros(24)], [[0, 0, shape_r], [0, 0, -shape_r]]])
    if isinstance(shape, Ellipsoid):
        abc = np.array([shape.a(), shape.b(), shape.c()])
        return np.vstack([np.c_[ring, np.zeros(24)], [[0, 0, 1], [0, 0, -1]]]) * abc
    if isinstance(shape, (Cylinder, Capsule)):
        r, half = shape.radius(), shape.length() / 2
        extra = r if isinstance(shape, Capsule) else 0.0
        pts = [np.c_[ring * r, np.full(24, z)] for z in (-half, half)]
        pts.append(np.array([[0, 0, -half - extra], [0, 0, half + extra]]))
        return np.vstack(pts)
    if isinstance(shape, (Mesh, Convex)):
        import trimesh

        mesh = trimesh.load(shape.filename(), force="mesh")
        return np.asarray(mesh.vertices) * shape.scale()
    raise AssetError(f"unsupported collision shape {type(shape).__name__}")


def describe_body(plant, scene_graph, body, label: str):
    """Footprint hull, lowest z and height of a body's collision geometry in its own frame."""
    inspector = scene_graph.model_inspector()
    geometry_ids = plant.GetCollisionGeometriesForBody(body)
    if not geometry_ids:
        raise AssetError(f"{label}: the model has no collision geometry; add <collision> elements")
    points = []
    for gid in geometry_ids:
        X_BG = inspector.GetPoseInFrame(gid)
        local = _shape_points(inspector.GetShape(gid))
        points.append((X_BG.rotation().matrix() @ local.T).T + X_BG.translation())
    pts = np.vstack(points)
    return convex_hull(pts[:, :2]), float(pts[:, 2].min()), float(np.ptp(pts[:, 2]))


def folder_library(folder: Path) -> dict[str, ObjectModel]:
    """Every SDF/URDF object in `folder` by model name."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    folder = Path(folder)
    if not folder.is_dir():
        raise AssetError(f"{folder}: object folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MODEL_SUFFIXES)
    if not files:
        raise AssetError(f"{folder}: no .sdf or .urdf model files in the object folder")
    packages = local_packages(folder.resolve())
    library = {}
    for path in files:
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        try:
            models = make_parser(plant, packages).AddModels(str(path))
        except Exception as exc:  # Drake reports parse errors as RuntimeError
            raise AssetError(f"{path}: could not read the model: {exc}") from exc
        bodies = [plant.get_body(i) for m in models for i in plant.GetBodyIndices(m)]
        if len(models) != 1 or len(bodies) != 1:
            raise AssetError(f"{path}: expected one model with one body; found {len(models)} models, "
                             f"{len(bodies)} bodies")
        footprint, bottom_z, height = describe_body(plant, scene_graph, bodies[0], str(path))
        name = plant.GetModelInstanceName(models[0])
        com = tuple(float(c) for c in bodies[0].default_com())
        library[name] = ObjectModel(name=name, sdf=path, mass=bodies[0].default_mass(),
                                    footprint=footprint, bottom_z=bottom_z, height=height,
                                    symmetry=1, split="all", source=f"folder {folder}", packages=packages,
                                    com=com)
    return library
