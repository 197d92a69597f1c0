"""The user cache folder where converted models are kept between runs, and how a cache entry
is published so that processes building it at the same time do not tear it apart."""

import os
import shutil
import tempfile
from pathlib import Path


def cache_root() -> Path:
    """`$TAMP_REARR_CACHE`, else `$XDG_CACHE_HOME/tamp_rearr`, else ~/.cache/tamp_rearr."""
    explicit = os.environ.get("TAMP_REARR_CACHE")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "tamp_rearr"


def private_build_dir(out: Path) -> Path:
    """A new, empty folder beside `out`, this process's alone, to build `out` in. Benchmark
    workers on a fresh machine all find the cache empty at once and build the same entry; with
    one shared temporary name, one worker renamed the folder away while another was still
    writing into it (every episode of the first benchmark on a new machine raised)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f"{out.name}.tmp-", dir=out.parent))


def publish(tmp: Path, out: Path, replace: bool = False) -> None:
    """Move the finished build folder `tmp` to `out` in one rename. Where `out` already exists,
    another process has published the same entry first: keep that one and drop ours, unless
    `replace` (`out` is stale and must go)."""
    if replace:
        shutil.rmtree(out, ignore_errors=True)
    try:
        os.rename(tmp, out)  # a folder onto an existing non-empty folder fails: that is the race
    except OSError:
        if not out.exists():
            raise
    shutil.rmtree(tmp, ignore_errors=True)  # what is left of ours when another's was kept
