"""One line per step of an episode's log, and where the named objects moved (simulator truth, for
reading a logged episode only): python steps_summary.py EPISODE [OBJECT ...]"""
import gzip, json, math, os, sys
ep = sys.argv[1]; watch = sys.argv[2:]
prev = {}
for line in (gzip.open(ep + "/steps.jsonl.gz", "rt") if os.path.exists(ep + "/steps.jsonl.gz") else open(ep + "/steps.jsonl")):
    r = json.loads(line); a = r["action"]; d = r.get("decision") or {}
    objs = r["state"]["world"]["objects"]
    moved = []
    for n in watch:
        p = objs.get(n)
        if p is None: continue
        if n in prev and math.dist(prev[n][:2], p[:2]) > 0.01:
            moved.append(f"{n}->({p[0]:.3f},{p[1]:.3f},{p[2]:.3f})")
        prev[n] = p
    print(r["step"], a["kind"], d.get("object_key"), d.get("proposal"), f"x={a.get('x',0):.3f} y={a.get('y',0):.3f}",
          "ok" if r["success"] else ("FAIL" if r["executed"] else "notexec"), (r.get("reason") or "")[:110], " ".join(moved))
