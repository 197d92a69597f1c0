"""from-step with AgentMemory.crowded_out set for one object in the resumed memory (for logs written before
it existed): python inject_crowded.py EPISODE STEP OUT KEY SPENT X Y (X, Y: its goal placement's TCP)"""
import sys
from tamp_rearr.policy import agent as G
from tamp_rearr import cli
ep, step, out, key, spent, x, y = sys.argv[1:8]
orig = G.memory_from_json
def patched(data):
    memory, extra = orig(data)
    memory.crowded_out[key] = (int(spent), (float(x), float(y)), 0)
    print("INJECTED", key, memory.crowded_out[key], "attempts", memory.attempts.get(key), flush=True)
    return memory, extra
G.memory_from_json = patched
sys.argv = ["tamp-rearr", "from-step", ep, step, "--out", out]
cli.main()
