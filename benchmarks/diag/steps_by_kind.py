"""Where the steps of a Table 3 benchmark's completed episodes go, graph by graph, over the
episodes completed under every graph (paired): python steps_by_kind.py BENCH_DIR [OBJECTS]
(BENCH_DIR as written by `tamp-rearr bench --tables table3`; OBJECTS 10 or 20, default 20)."""
import collections
import gzip
import json
import sys
from pathlib import Path

GRAPHS = ("none", "position", "accessibility")
bench, objects = Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "20"
results = {}
for g in GRAPHS:
    for f in sorted(bench.glob(f"table3_{objects}objects_{g}_agent/seed_*/episode_*/result.json")):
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
