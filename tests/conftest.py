import os

# A hidden download (package://drake_models, ...) must fail fast, not hang on a closed network.
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")
# Under pytest-xdist each worker has a core of its own: torch's and OpenMP's thread pools sized
# for the whole machine would fight over the cores.
if "PYTEST_XDIST_WORKER" in os.environ:
    os.environ.setdefault("OMP_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SHARED_YCB = ROOT.parent / "shared" / "assets" / "drake_models" / "ycb"


@pytest.fixture(scope="session")
def generators():
    """One EpisodeGenerator per scenario file, built once (a world takes ~1.5 s)."""
    from tamp_rearr.config import load_scenario
    from tamp_rearr.sim.episode import EpisodeGenerator

    cache = {}

    def get(name: str):
        if name not in cache:
            cache[name] = EpisodeGenerator(load_scenario(SCENARIOS / f"{name}.yaml"))
        return cache[name]

    return get


def needs_shared_ycb():
    return pytest.mark.skipif(not SHARED_YCB.is_dir(), reason=f"shared YCB assets not found at {SHARED_YCB}")
