"""For each given episode folder: for the keys left at the give-up, what their actions were."""
import collections, gzip, json, os, re, sys
for ep in sys.argv[1:]:
    res = json.load(open(ep + "/result.json"))
    left = re.findall(r"(goal:\d+|none:\d+:\d+) \(6 attempts\)", res["stop_reason"] or "")
    rows = collections.defaultdict(list)
    for line in (gzip.open(ep + "/steps.jsonl.gz", "rt") if os.path.exists(ep + "/steps.jsonl.gz") else open(ep + "/steps.jsonl")):
        r = json.loads(line); d = r.get("decision") or {}
        k = d.get("object_key")
        if k in left:
            tag = r["action"]["kind"][0] + ("+" if r["success"] else ("x" if r["executed"] else "-"))
            if r["action"]["kind"] == "PLACE" and not r["executed"]:
                reason = r["reason"] or ""
                tag += "n" if "neighbour" in reason else ("j" if "joint" in reason else "o")
            rows[k].append(f"{r['step']}:{tag}")
    print(ep.split("bench/")[-1], res["stop_reason"][-60:])
    for k, v in rows.items():
        print("   ", k, " ".join(v))
