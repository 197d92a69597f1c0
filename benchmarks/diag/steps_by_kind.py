"""Where the steps of a Table 3 benchmark's completed episodes go, graph by graph, over the
episodes completed under every graph (paired):
python steps_by_kind.py BENCH_DIR [OBJECTS] [GRAPH=BENCH_DIR ...]
(BENCH_DIR as written by `tamp-rearr bench --tables table3`; OBJECTS 10 or 20, default 20;
each GRAPH=BENCH_DIR adds that graph's cell from another benchmark folder, e.g.
unsequenced=docs/bench/table3_20_at_835c076, to pair cells run at different commits)."""
import collections
import gzip
import json
import sys
from pathlib import Path

bench = Path(sys.argv[1])
objects = next((a for a in sys.argv[2:] if "=" not in a), "20")
cells = {g: bench for g in ("none", "position", "accessibility")}
cells.update({g: Path(d) for g, d in (a.split("=", 1) for a in sys.argv[2:] if "=" in a)})
GRAPHS = tuple(cells)
results = {}
for g, folder in cells.items():
    for f in sorted(folder.glob(f"table3_{objects}objects_{g}_agent/seed_*/episode_*/result.json")):
        d = json.loads(f.read_text())
        results.setdefault((f.parent.parent.name, d["index"]), {})[g] = (f.parent, d)
paired = sorted(k for k, v in results.items() if len(v) == len(GRAPHS) and all(d["completed"] for _, d in v.values()))
print(f"episodes completed under every graph: {len(paired)} {[i for _, i in paired]}")
for g in GRAPHS:
    counts, steps, early = collections.Counter(), [], []
    for k in paired:
        folder, d = results[k][g]
        steps.append(d["planning_steps"])
        log = folder / "steps.jsonl.gz"
        rows = [json.loads(line) for line in (gzip.open(log, "rt") if log.exists() else open(folder / "steps.jsonl"))]
        done = [r for r in rows if r["executed"]]
        bins = [n for n, r in enumerate(done) if r["action"]["kind"] == "DISCARD"]
        if bins:  # the share of its binnings in the first half of its executed actions
            early.append(sum(n < len(done) / 2 for n in bins) / len(bins))
        for r in rows:
            if not r["executed"]:
                counts["not executed (refused plans)"] += 1
                continue
            kind, why = r["action"]["kind"], r["decision"].get("why") or ""
            if kind == "PLACE":
                kind = "PLACE aside" if "buffer" in why else "PLACE back" if "put it back" in why else "PLACE at goal"
            counts[kind] += 1
            if r["decision"].get("room_for"):
                counts["(of them: making room)"] += 1
            if kind == "GRASP" and "clear the goal spot" in why:
                counts["(of them: clearing an occupant)"] += 1
    n = max(1, len(paired))
    print(f"{g}: {sum(steps) / n:.1f} planning steps;", ", ".join(f"{k} {v / n:.1f}" for k, v in sorted(counts.items())),
          *([f"; binned in the first half of the actions: {100 * sum(early) / len(early):.0f} %"] if early else []))
