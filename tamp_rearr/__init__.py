"""tamp_rearr: selective object rearrangement in clutter, on Drake."""

__version__ = "0.1.0"
