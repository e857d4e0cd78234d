#!/usr/bin/env bash
# before (b352ef0, /work/wt-start27, imported through PYTHONPATH) vs after (main), interleaved on core 1
set -u
R=/work/scratch/ab27
lat() { (cd $1 && . /work/main/.venv/bin/activate && PYTHONPATH=$1 taskset -c 1 python -m ttjax bench plan --players focused,defensive --latency-balls 60 --batches '' --success-balls 0 --phase-balls 0 --out $R/lat-$2-$3 > $R/lat-$2-$3.log 2>&1); }
thr() { (cd $1 && . /work/main/.venv/bin/activate && PYTHONPATH=$1 taskset -c 1 python -m ttjax bench plan --players focused,defensive --latency-balls 0 --batches 300 --success-balls 0 --phase-balls 0 --repeats 2 --out $R/thr-$2-$3 > $R/thr-$2-$3.log 2>&1); }
for r in 1 2; do lat /work/wt-start27 before $r; lat /work/main after $r; done
for r in 1; do thr /work/wt-start27 before $r; thr /work/main after $r; done
echo done > $R/DONE
