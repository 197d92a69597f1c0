"""The user cache folder where converted models are kept between runs."""

import os
from pathlib import Path


def cache_root() -> Path:
    """`$TAMP_REARR_CACHE`, else `$XDG_CACHE_HOME/tamp_rearr`, else ~/.cache/tamp_rearr."""
    explicit = os.environ.get("TAMP_REARR_CACHE")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "tamp_rearr"
