#!/usr/bin/env bash
# before (b66a4ee, /work/wt-start26) vs after (main): latency + phases, then batch throughput, interleaved on core 1
set -u
R=/work/scratch/ab26
lat() { (cd $1 && . .venv/bin/activate && taskset -c 1 ttjax bench plan --players focused,defensive --latency-balls 60 --batches '' --success-balls 0 --phase-balls 30 --out $R/lat-$2-$3 > $R/lat-$2-$3.log 2>&1); }
thr() { (cd $1 && . .venv/bin/activate && taskset -c 1 ttjax bench plan --players focused,defensive --latency-balls 0 --batches 300 --success-balls 0 --phase-balls 0 --repeats 2 --out $R/thr-$2-$3 > $R/thr-$2-$3.log 2>&1); }
for r in 1 2; do lat /work/wt-start26 before $r; lat /work/main after $r; done
for r in 1; do thr /work/wt-start26 before $r; thr /work/main after $r; done
echo done > $R/DONE
