import sys, json, collections, jax
jax.config.update("jax_enable_x64", True)
from ttjax.bench.plan import success, latency
from ttjax.constants import TOPSPIN
from ttjax.planning.types import PlannerConfig
f = float(sys.argv[1])
cfg = PlannerConfig(start_time_fraction=f)
out = {}
for name, spin in [("none", None), ("topspin", TOPSPIN)]:
    r = success("defensive", 100, cfg, spin=spin)
    tot = collections.Counter()
    for side, s in r.items():
        tot["valid"] += s["valid"]; tot["returned"] += s["returned"]
        for k, n in s["status_counts"].items(): tot[k] += n
    out[name] = dict(tot)
    print(f, name, dict(tot), "returned %.2f%% converged %.1f%%" % (100 * tot["returned"] / tot["valid"], 100 * tot["converged"] / tot["valid"]), flush=True)
l = latency("defensive", 60, cfg)
print(f, "latency", {k: l[k] for k in ("median_ms", "p90_ms", "median_iterations", "mean_iterations")}, l["status_counts"], flush=True)
out["latency"] = l
json.dump(out, open(f"/work/scratch/dpf/f{f}.json", "w"), indent=1)
