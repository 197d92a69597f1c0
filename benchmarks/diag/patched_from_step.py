"""from-step with module constants patched: python patched_from_step.py EP STEP OUT MODULE.NAME=VALUE ..."""
import sys, importlib
from tamp_rearr import cli
ep, step, out, *patches = sys.argv[1:]
for p in patches:
    name, value = p.split("=")
    mod, attr = name.rsplit(".", 1)
    setattr(importlib.import_module(mod), attr, eval(value))
    print("PATCHED", name, "=", value, flush=True)
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
