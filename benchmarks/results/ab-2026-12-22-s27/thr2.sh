#!/usr/bin/env bash
# batch 300 on both cores (threads): before (b352ef0) vs after (main), alternated
set -u
R=/work/scratch/ab27
thr() { (cd $1 && . /work/main/.venv/bin/activate && PYTHONPATH=$1 python -m ttjax bench plan --players focused,defensive --latency-balls 0 --batches 300 --success-balls 0 --phase-balls 0 --repeats 2 --out $R/thr2-$2-$3 > $R/thr2-$2-$3.log 2>&1); }
for r in 1 2; do thr /work/wt-start27 before $r; thr /work/main after $r; done
echo done > $R/DONE2
