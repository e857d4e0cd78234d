"""The benchmark tables: one table per section with one meaning per header; real compile times; no MJX
baseline for a kinematic loop. Pure functions on records: nothing is compiled."""

from ttjax.bench import plan as bench_plan
from ttjax.bench import sim as bench_sim

RECORD = {
    "phases": {"balls": 3, "prediction": {"compile_s": 1.5, "median_ms": 0.4, "p90_ms": 0.5}},
    "players": {
        "focused": {
            "latency": {"n": 5, "compile_s": 31.0, "median_ms": 7.0, "p90_ms": 9.0, "median_iterations": 20.0},
            "throughput": [
                {"batch": 1, "compile_s": 31.0, "median_s": 0.007, "strikes_per_s": 140.0, "mode": "one", "threads": 1}
            ],
            "success": {
                "left": {"returned": 9, "valid": 10, "return_rate_of_valid": 0.9, "usable_but_not_returned": 1}
            },
        }
    },
}


def test_plan_tables_are_separate_with_unambiguous_headers():
    tables = bench_plan.tables(RECORD)
    assert [t[0] for t in tables] == [
        "preparation phases, one ball",
        "single-ball latency (AOT, jit-warm)",
        "batch throughput",
        "verified success per gun side",
    ]
    for _, columns, rows in tables:
        assert all(" / " not in c for c in columns)  # no header with two meanings
        assert all(len(r) == len(columns) for r in rows)
    latency, throughput = tables[1], tables[2]
    assert latency[2] == [["focused", 31.0, 7.0, 9.0, 20.0, 5]]
    # how the batch was solved, then batch 1's compile: the latency section's real one
    assert throughput[2][0][:5] == ["focused", 1, "one", 1, 31.0]
    assert bench_plan.tables({"players": {}}) == []


def test_planner_compiles_once_per_batch_from_scratch(monkeypatch):
    cleared, built = [], []
    monkeypatch.setattr(bench_plan.jax, "clear_caches", lambda: cleared.append(1))
    monkeypatch.setattr(bench_plan, "compile_planner", lambda b, **k: built.append(b) or f"planner{b}")
    planners = {}
    first = bench_plan.compiled(planners, 1, "focused", bench_plan.PlannerConfig())
    again = bench_plan.compiled(planners, 1, "focused", bench_plan.PlannerConfig())
    assert first == again and first[0] == "planner1" and built == [1] and cleared == [1]
    bench_plan.compiled(planners, 100, "focused", bench_plan.PlannerConfig())
    assert built == [1, 100] and cleared == [1, 1]


def test_kinematic_loop_has_no_mjx_ratio():
    assert "loop/bare" in bench_sim.columns(bare=True, kinematic=False)
    kin = bench_sim.columns(bare=True, kinematic=True)
    assert "loop/bare" not in kin and any("reference; loop is kinematic" in c for c in kin)
    assert not any("bare" in c for c in bench_sim.columns(bare=False, kinematic=True))
