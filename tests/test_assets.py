"""The object library, object folders and the converted Panda model."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_YCB, needs_shared_ycb
from tamp_rearr.assets.builtin_objects import BUILTIN, builtin_library
from tamp_rearr.assets.object_folder import folder_library
from tamp_rearr.assets.panda import panda_files
from tamp_rearr.config import WorldConfig
from tamp_rearr.errors import AssetError
from tamp_rearr.types import PlanarPose


def test_builtin_library_has_twenty_distinct_objects_in_two_disjoint_splits():
    lib = builtin_library()
    assert len(lib) >= 20
    train = {n for n, m in lib.items() if m.split == "train"}
    test = {n for n, m in lib.items() if m.split == "test"}
    assert train and test and not train & test and train | test == set(lib)
    colours = [tuple(d.parts[0].rgba) for d in BUILTIN]
    assert len(set(colours)) == len(colours), "every object should look different"
    for m in lib.values():
        assert m.mass > 0 and m.footprint_area > 0 and m.height > 0
        assert m.sdf.is_file()


def test_builtin_dimensions_follow_ycb():
    lib = builtin_library()
    soup = lib["tomato_soup_can"]  # YCB 005: 66 mm across, 101 mm tall, 349 g
    assert soup.height == pytest.approx(0.101, abs=1e-3)
    assert 2 * soup.radius == pytest.approx(0.067, abs=2e-3)
    assert soup.mass == pytest.approx(0.349)
    sugar = lib["sugar_box"]  # YCB 004: 38 x 89 x 175 mm, standing on its side
    assert sugar.footprint_area == pytest.approx(0.175 * 0.039, rel=0.03)


def write_sdf(path, body):
    path.write_text(f"<?xml version='1.0'?><sdf version='1.7'><model name='{path.stem}'>"
                    f"<link name='l'>{body}</link></model></sdf>")


def _flat_faces(part):
    """The flat faces of an unrotated box or upright cylinder part: (axis, outward sign,
    coordinate, (lo, hi) bounds on the other two axes)."""
    if any(part.rpy) or part.kind not in ("box", "cylinder"):
        return []
    half = np.array(part.size) / 2 if part.kind == "box" else np.array([part.size[0], part.size[0], part.size[1] / 2])
    centre = np.array(part.xyz)
    faces = []
    for axis in range(3) if part.kind == "box" else (2,):
        others = [a for a in range(3) if a != axis]
        bounds = tuple((centre[a] - half[a], centre[a] + half[a]) for a in others)
        faces += [(axis, sign, centre[axis] + sign * half[axis], bounds) for sign in (-1, 1)]
    return faces


def test_no_two_parts_of_a_builtin_object_share_a_visible_face():
    # Coplanar faces z-fight in the renderer: the colour the camera sees flickers with the pose,
    # and the goal matching lost a potted meat can whose lid showed blue stripes in the goal image.
    clashes = []
    for obj in BUILTIN:
        faces = [(i, f) for i, part in enumerate(obj.parts) for f in _flat_faces(part)]
        bottom = min(c for _, (axis, sign, c, _) in faces if axis == 2 and sign < 0) if faces else None
        for k, (i, (axis, sign, c, bounds)) in enumerate(faces):
            for j, (axis2, sign2, c2, bounds2) in faces[k + 1:]:
                if j == i or (axis, sign) != (axis2, sign2) or abs(c - c2) > 1e-6:
                    continue
                if axis == 2 and sign < 0 and abs(c - bottom) < 1e-6:
                    continue  # on the table, out of sight
                if all(min(a[1], b[1]) - max(a[0], b[0]) > 1e-6 for a, b in zip(bounds, bounds2)):
                    clashes.append((obj.name, i, j, "xyz"[axis], sign))
    assert not clashes


def test_folder_errors_name_the_file(tmp_path):
    with pytest.raises(AssetError, match="not found"):
        folder_library(tmp_path / "absent")
    with pytest.raises(AssetError, match="no .sdf or .urdf"):
        folder_library(tmp_path)
    write_sdf(tmp_path / "ghost.sdf", "<inertial><mass>0.1</mass></inertial>"
              "<visual name='v'><geometry><box><size>0.05 0.05 0.05</size></box></geometry></visual>")
    with pytest.raises(AssetError) as info:
        folder_library(tmp_path)
    assert "ghost.sdf" in str(info.value) and "no collision geometry" in str(info.value)
    (tmp_path / "ghost.sdf").write_text("<sdf version='1.7'><model name='broken'>")
    with pytest.raises(AssetError) as info:
        folder_library(tmp_path)
    assert "ghost.sdf" in str(info.value) and "could not read" in str(info.value)


def test_a_folder_of_models_becomes_an_object_set(tmp_path):
    write_sdf(tmp_path / "block.sdf", "<inertial><mass>0.2</mass></inertial>"
              "<collision name='c'><geometry><box><size>0.04 0.06 0.05</size></box></geometry></collision>")
    (block,) = folder_library(tmp_path).values()
    assert block.name == "block" and block.mass == pytest.approx(0.2)
    assert block.footprint_area == pytest.approx(0.04 * 0.06)
    assert block.bottom_z == pytest.approx(-0.025) and block.height == pytest.approx(0.05)


@needs_shared_ycb()
def test_shared_ycb_objects_load_and_render():
    from tamp_rearr.sim.world import World

    lib = folder_library(SHARED_YCB)
    assert set(lib) == {"003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "006_mustard_bottle",
                        "009_gelatin_box", "010_potted_meat_can"}
    world = World(WorldConfig(), list(lib.values()))
    spots = [(0.33, -0.18), (0.33, 0.0), (0.33, 0.18), (0.58, -0.18), (0.58, 0.0), (0.58, 0.18)]
    for (x, y), model in zip(spots, lib.values()):
        world.set_pose(model.name, PlanarPose(x, y, -model.bottom_z + 0.002, 0.3))
    world.advance(0.5)
    obs = world.render()
    seen = set(np.unique(obs.label))
    for model in lib.values():
        assert world.objects[model.name].label in seen, f"{model.name} not visible"
        assert world.planar_pose(model.name).z > -0.01  # on the table, not through it
    # The scanned textures render: the cracker box's pixels are not one flat colour.
    box = obs.rgb[obs.label == world.objects["003_cracker_box"].label]
    assert box.std(axis=0).mean() > 10


def test_panda_conversion_is_cached_and_rebuilt_when_stale(tmp_path):
    first = panda_files(cache=tmp_path)
    assert first.urdf.is_file() and first.srdf.is_file()
    text = first.urdf.read_text()
    assert "package://" not in text and ".dae" not in text
    mtime = first.urdf.stat().st_mtime_ns
    assert panda_files(cache=tmp_path).urdf.stat().st_mtime_ns == mtime  # cached
    stamp = first.urdf.parent / "stamp.json"
    stamp.write_text(json.dumps({"version": "stale"}))
    rebuilt = panda_files(cache=tmp_path)
    assert json.loads(stamp.read_text())["version"] == rebuilt.version


def _build_cache_at(args):
    """In a worker process: wait for the common start time, then build both cache entries."""
    import time

    cache, start = args
    time.sleep(max(0.0, start - time.time()))
    library = builtin_library(cache=Path(cache))
    urdf = panda_files(cache=Path(cache)).urdf
    return sorted(library), str(urdf)


def test_two_processes_building_an_empty_cache_at_once_both_get_it_whole(tmp_path):
    # Benchmark workers on a fresh machine all find the cache empty at the same moment.
    import multiprocessing as mp
    import time

    start = time.time() + 8.0  # both workers have imported by then
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(_build_cache_at, [(str(tmp_path), start)] * 2)
    assert results[0] == results[1]
    names, urdf = results[0]
    assert Path(urdf).is_file()
    folder = next(tmp_path.glob("objects-*"))
    assert all((folder / f"{n}.sdf").is_file() for n in names)
    assert not list(tmp_path.glob("*.tmp*")), "a half-built entry was left behind"
