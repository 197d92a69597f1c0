"""Drake's Meshcat server (localhost), also where DRAKE_ALLOW_NETWORK forbids downloads.

Drake reads DRAKE_ALLOW_NETWORK (a ':'-separated allow-list, or "none") in the Meshcat
constructor. Our tests set it to "none" so that a hidden model download fails fast; a replay
or live view still needs the local Meshcat server, so "meshcat" alone is allowed for that
constructor and the variable is restored at once (package downloads stay forbidden).
"""

from __future__ import annotations

import os


def start_meshcat():
    from pydrake.geometry import Meshcat

    saved = os.environ.get("DRAKE_ALLOW_NETWORK")
    if saved is not None and "meshcat" not in saved.split(":"):
        os.environ["DRAKE_ALLOW_NETWORK"] = "meshcat"
    try:
        return Meshcat()
    finally:
        if saved is None:
            os.environ.pop("DRAKE_ALLOW_NETWORK", None)
        else:
            os.environ["DRAKE_ALLOW_NETWORK"] = saved
