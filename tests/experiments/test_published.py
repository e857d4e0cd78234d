"""A sweep's [published] table: validated against the sweep's conditions; ttjax's counts beside the paper's,
each with its Wilson 95 % interval."""

import math

import pyarrow as pa
import pytest

from ttjax.experiments import SweepError, parse_sweep, wilson
from ttjax.experiments.published import compare, comparison_markdown
from ttjax.sim.outcome import Outcome

AXES = {"player": ["vhp@-0.6", "focused"], "replan_rate": [0.0, 25.0], "seed": [0, 1]}


def _config(*figures, source="[K18] Table 2"):
    return parse_sweep({"axes": AXES, "published": {"source": source, "figures": list(figures)}})


@pytest.mark.parametrize(
    ("figure", "key"),
    [
        ({"where": {"player": "vhp@-0.6"}, "returned": 3}, r"published.figures\[0\].of: .*returned"),
        ({"where": {"player": "vhp@-0.6"}, "returned": 51, "of": 50}, r"published.figures\[0\].returned: 51 is more"),
        ({"where": {"player": "defensive"}, "returned": 1, "of": 5}, r"published.figures\[0\].where: matches none"),
        ({"where": {"gun_pos": [0, 0, 0]}, "claim": "x"}, r"published.figures\[0\].where.gun_pos: not an axis"),
        ({"where": {"replan_rate": -1.0}, "claim": "x"}, r"published.figures\[0\].where.replan_rate: must be >= 0"),
        ({"returned": 1, "of": 5, "hits": 2}, r"published.figures\[0\].hits: unknown key"),
        ({"where": {"player": "focused"}}, r"published.figures\[0\]: states no figure"),
        ({"mean_hit_offset": -0.01}, r"published.figures\[0\].mean_hit_offset: must be >= 0"),
    ],
)
def test_published_figures_are_validated(figure, key):
    with pytest.raises(SweepError, match=f"^{key}"):
        _config(figure)


def test_published_needs_a_table_of_known_keys():
    with pytest.raises(SweepError, match=r"^published.year: unknown key"):
        parse_sweep({"axes": AXES, "published": {"year": 2018}})


def test_published_figures_do_not_change_the_fingerprint():
    """Editing what the paper reports re-summarises a finished folder instead of refusing it."""
    a = _config({"where": {"player": "focused"}, "returned": 151, "of": 200})
    b = _config({"where": {"player": "focused"}, "returned": 150, "of": 200})
    assert a.fingerprint == b.fingerprint == parse_sweep({"axes": AXES}).fingerprint
    assert a.published.figures[0].counts == {"returned": 151}


def _results():
    """Eight hand-made trials: VHP and FP, planning once and correcting; offsets in m."""
    players = ["vhp@-0.6"] * 4 + ["focused"] * 4
    rates = [0.0, 0.0, 25.0, 25.0] * 2
    outcome = (
        [Outcome.RETURNED, Outcome.MISSED, Outcome.RETURNED, Outcome.OUT] + [Outcome.RETURNED] * 3 + [Outcome.INVALID]
    )
    hit = [o in (Outcome.RETURNED, Outcome.OUT) for o in outcome]
    offset = [0.002, math.nan, 0.004, 0.003, 4.8e-6, 5.6e-6, 5.0e-6, math.nan]
    return pa.table(
        {
            "player": players,
            "replan_rate": rates,
            "seed": [0, 1] * 4,
            "outcome": pa.array([int(o) for o in outcome], pa.int32()),
            "hit": hit,
            "hit_offset": offset,
        }
    )


def test_compare_pools_the_conditions_of_each_figure():
    cfg = _config(
        {"where": {"player": "vhp@-0.6", "replan_rate": 0.0}, "returned": 37, "of": 50},
        {"where": {"player": "focused"}, "returned": 151, "hit": 160, "of": 200, "mean_hit_offset": 0.018},
        {"where": {"replan_rate": 25.0}, "claim": "corrections help"},
    )
    rows = compare(_results(), cfg.published)
    by = {(r["where"], r["metric"]): r for r in rows}
    vhp = by["player=vhp@-0.6, replan_rate=0.0", "returned"]
    assert (vhp["ttjax"], vhp["ttjax_n"], vhp["published"], vhp["published_n"]) == (1, 2, 37, 50)
    assert (vhp["ttjax_lo"], vhp["ttjax_hi"]) == wilson(1, 2)
    assert (vhp["published_value"], vhp["published_lo"], vhp["published_hi"]) == (37 / 50, *wilson(37, 50))
    fp_hit = by["player=focused", "hit"]
    assert (fp_hit["ttjax"], fp_hit["ttjax_n"], fp_hit["published"]) == (3, 4, 160)  # invalid balls count
    fp_offset = by["player=focused", "mean_hit_offset"]
    assert fp_offset["ttjax"] == pytest.approx((4.8e-6 + 5.6e-6 + 5.0e-6) / 3, rel=1e-12)  # metres, hits only
    claim = by["replan_rate=25.0", "returned"]
    assert (claim["ttjax"], claim["ttjax_n"], claim["published"]) == (2, 4, None)
    assert claim["note"] == "corrections help"
    text = comparison_markdown(rows, "k18")
    assert "| [K18] Table 2 | player=vhp@-0.6, replan_rate=0.0 | returned | 1 / 2 = 50.0 % [9.5, 90.5] |" in text
    assert "37 / 50 = 74.0 % [60.4, 84.1]" in text
    # offsets in mm: the Focused Player's 5 µm is not read as metres
    assert "| 0.00513 mm | 18 mm |" in text


def test_a_figure_without_trials_says_so():
    """A folder resumed before all its chunks ran, or a figure whose conditions are not in the results."""
    import pyarrow.compute as pc

    cfg = _config({"where": {"player": "focused"}, "returned": 151, "of": 200})
    t = _results()
    rows = compare(t.filter(pc.equal(t["player"], "vhp@-0.6")), cfg.published)
    assert rows[0]["ttjax_n"] == 0 and math.isnan(rows[0]["ttjax_value"])
    assert "| no trials | 151 / 200 = 75.5 % [69.1, 80.9] |" in comparison_markdown(rows, "k18")
