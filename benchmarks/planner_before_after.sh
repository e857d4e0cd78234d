#!/usr/bin/env bash
# Planner before (50bd95f, session start) / after (HEAD) on this machine, one after the other.
# Usage: OLD=/path/to/checkout-of-50bd95f bash benchmarks/planner_before_after.sh   (from the repo root)
. "${VENV:-.venv}/bin/activate"
mkdir -p "${OUT:=bench-results/before-after}"
echo "== before (50bd95f)"; date
PYTHONPATH="${OLD:?set OLD to a checkout of 50bd95f}" python -m ttjax bench plan --players focused,defensive --latency-balls 30 --batches 1,100 --success-balls 0 --repeats 2 --out "$OUT/before" 2>&1 | grep -v Warn | tail -12
echo "== after (HEAD)"; date
PYTHONPATH="${NEW:-$PWD}" python -m ttjax bench plan --players focused,defensive --latency-balls 30 --batches 1,100 --success-balls 0 --repeats 2 --phase-balls 30 --out "$OUT/after" 2>&1 | grep -v Warn | tail -16
date
