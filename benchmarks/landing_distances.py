"""Where the returns of a sweep landed, per condition: how far behind the net line, short of it, wide, long.

    python benchmarks/landing_distances.py SWEEP_FOLDER [SWEEP_FOLDER ...]

Reads the chunk files of ``ttjax sweep`` result folders (columns ``landing_x``, ``landing_y``, ``outcome_name``,
``label``, ``player``) and prints, per player and condition, the outcomes, the hit balls that landed short of
the net line (on the robot's side), wide of the side lines or long of the far end, and the 10/50/90 %
quantiles of the landing's distance behind the net line and from the nearest edge of the opponent's court, m
(the table of ``ttjax.Params()``). Used for the Defensive Player's margins (docs/players.md#defensive-player).
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ttjax import Params


def _table(folder: Path) -> pa.Table:
    files = sorted(folder.glob("chunk-*.parquet"))
    if not files:
        raise SystemExit(f"landing_distances: {folder}: no chunk-*.parquet files (not a sweep results folder)")
    return pa.concat_tables([pq.read_table(f) for f in files])


def report(folder: Path) -> None:
    t = Params().table
    tab = _table(folder)
    label = np.array(tab["label"].to_pylist(), dtype=object)
    player = np.array(tab["player"].to_pylist(), dtype=object)
    outcome = np.array(tab["outcome_name"].to_pylist(), dtype=object)
    lx = np.array(tab["landing_x"].to_pylist(), dtype=float)
    ly = np.array(tab["landing_y"].to_pylist(), dtype=float)
    print(f"{folder}: {tab.num_rows} trials")
    for pl, lab in sorted(set(zip(player, label, strict=True))):
        sel = (player == pl) & (label == lab)
        landed = sel & np.isfinite(ly)
        behind = t.y_net - ly[landed]
        side = 0.5 * t.width - np.abs(lx[landed] - t.x_center)
        edge = np.minimum(np.minimum(side, behind), ly[landed] - t.y_far)
        counts = dict(Counter(outcome[sel]))
        print(f"  {pl} | {lab}: {counts}")
        if landed.any():
            q = lambda a: np.round(np.percentile(a, [10, 50, 90]), 3).tolist()
            print(
                f"    landed {landed.sum()}: short of the net line {(behind < 0).sum()}, wide {(side < 0).sum()}, "
                f"long {(ly[landed] < t.y_far).sum()}; behind the net line 10/50/90 % {q(behind)} m; "
                f"from the nearest edge {q(edge)} m"
            )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__.split("\n\n")[1].strip())
    for arg in sys.argv[1:]:
        report(Path(arg))
