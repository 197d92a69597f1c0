"""Loading a learned module's weights from models/, with errors a person can act on."""

from __future__ import annotations

from pathlib import Path


def load_weights(path, what: str, train_command: str, build):
    """`build(state)` turns the loaded state into the module; a missing or corrupt file raises
    AssetError naming the file and the command that makes it."""
    import torch

    from tamp_rearr.errors import AssetError

    path = Path(path)
    hint = f"train it with: {train_command}"
    if not path.is_file():
        raise AssetError(f"{path}: {what} weights not found; {hint}")
    try:
        return build(torch.load(path, map_location="cpu", weights_only=True))
    except Exception as exc:  # torch and load_state_dict raise many types for a bad file
        raise AssetError(f"{path}: cannot load {what} weights ({exc}); {hint}") from exc
