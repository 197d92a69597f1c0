"""The objects a scenario draws from, and whether its episodes can fit them."""

from __future__ import annotations

from tamp_rearr.assets.builtin_objects import builtin_library
from tamp_rearr.assets.object_folder import folder_library
from tamp_rearr.assets.object_model import ObjectModel
from tamp_rearr.config import Scenario
from tamp_rearr.errors import ScenarioError

# Fraction of the workspace that objects may cover: beyond it, random collision-free
# placement stalls (random sequential packing of mixed shapes jams near 0.5).
MAX_COVERAGE = 0.45


def scenario_objects(scenario: Scenario) -> list[ObjectModel]:
    """The scenario's object pool, in a fixed order, checked against its episode sizes."""
    file = scenario.source_file or "<scenario>"
    cfg = scenario.objects
    if cfg.source == "builtin":
        library = builtin_library()
    else:
        library = folder_library(scenario.resolve(cfg.folder))
    pool = [m for m in library.values() if cfg.split == "all" or m.split in (cfg.split, "all")]
    if cfg.include:
        unknown = [n for n in cfg.include if n not in library]
        if unknown:
            raise ScenarioError(f"{file}: field 'objects.include': unknown object {unknown[0]!r}; "
                                f"known objects: {', '.join(sorted(library))}")
        pool = [m for m in pool if m.name in cfg.include]
    pool.sort(key=lambda m: m.name)
    most = scenario.episode.initial_objects[1]
    if most > len(pool):
        raise ScenarioError(
            f"{file}: field 'episode.initial_objects': asks for up to {most} objects but the object "
            f"set (objects.source={cfg.source}, split={cfg.split}) has only {len(pool)}; "
            f"accepted: a maximum of at most {len(pool)}")
    wx, wy = scenario.world.workspace_x, scenario.world.workspace_y
    area = (wx[1] - wx[0]) * (wy[1] - wy[0])
    largest = sum(sorted((m.footprint_area for m in pool), reverse=True)[:most])
    if largest > MAX_COVERAGE * area:
        raise ScenarioError(
            f"{file}: field 'episode.initial_objects': {most} objects may cover {largest:.3f} m^2, more "
            f"than {MAX_COVERAGE:.0%} of the {area:.3f} m^2 workspace (world.workspace_x/y); "
            "accepted: fewer objects or a larger workspace")
    return pool
