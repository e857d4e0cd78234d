"""Tests of ttjax.data.trials: the example fixture, padding, unpadding, splitting, concatenation, pytrees."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from trialfiles import HEADER, csv_rows, example_trials, with_extras, write_text

import ttjax.data as ttdata
from ttjax.params import TableParams

example = pytest.fixture(example_trials, name="example")

# The fixture ------------------------------------------------------------------------------------------


def test_example_fixture_is_a_bouncing_ball_set(example):
    assert example.n_trials == 5 and example.source.endswith("example_trials.csv")
    assert 55 <= example.lengths.min() and example.lengths.max() <= 65 and len(set(example.lengths)) > 1
    for tr in example:
        np.testing.assert_allclose(np.diff(tr.t), 1 / 60, atol=1e-6)
        assert tr.pos[0, 1] < -4.0 and tr.pos[-1, 1] > -1.5  # launcher to past the bounce, flying towards +y
        j = int(np.argmin(tr.pos[:, 2]))
        assert 0 < j < len(tr.t) - 5 and abs(tr.pos[j, 2] - (-0.89)) < 0.04  # one bounce on the table top
        assert TableParams().y_net < tr.pos[j, 1] < TableParams().y_edge  # on the robot's court


def test_example_fixture_matches_its_generator(tmp_path, example_generator):
    out = example_generator.main(tmp_path / "regenerated.csv")
    assert out.read_bytes() == ttdata.example_trials_path().read_bytes()


def test_short_trials_can_be_dropped(tmp_path):
    path = write_text(tmp_path / "short.csv", HEADER + "".join(csv_rows(12, "a")) + "".join(csv_rows(5, "b")))
    with pytest.warns(UserWarning, match="trial 'b'"):
        trials = ttdata.load_trials(path, drop_short=True)
    assert trials.names == ("a",)
    assert ttdata.load_trials(path, min_points=5).names == ("a", "b")


# Containers -------------------------------------------------------------------------------------------


def test_padding_is_finite_and_repeats_the_last_sample(example):
    short = int(np.argmin(example.lengths))
    m = int(example.lengths[short])
    assert m < example.max_len and example.mask.sum() == example.lengths.sum()
    for a in (example.t, example.pos):
        assert np.isfinite(a).all()
    np.testing.assert_array_equal(
        example.pos[short, m:], np.broadcast_to(example.pos[short, m - 1], (example.max_len - m, 3))
    )
    assert (np.diff(example.t, axis=1) > 0).all()  # time keeps increasing through the padding
    assert not example.mask[short, m:].any() and example.mask[short, :m].all()
    src = with_extras(example)
    for k in src.extra:
        assert np.isfinite(src.extra[k]).all() and not src.extra_mask[k][short, m:].any()
    np.testing.assert_array_equal(src.extra["rx"][0, 3:5], src.extra["rx"][0, 2])  # gaps hold the last value


def test_trial_unpads_by_index_and_name(example):
    tr = example.trial("3")
    assert tr.name == "3" and tr.t.shape == (example.lengths[3],) and tr.pos.shape == (example.lengths[3], 3)
    np.testing.assert_array_equal(tr.pos, example.trial(3).pos)
    np.testing.assert_array_equal(example.trial(-1).t, example.trial(4).t)
    with pytest.raises(KeyError, match="no trial 'nope'"):
        example.trial("nope")


def test_split_is_deterministic_and_partitions():
    many = ttdata.make_trials([np.arange(5.0) / 60] * 20, [np.zeros((5, 3))] * 20)
    a, b = ttdata.split(many, 0.75, seed=3)
    a2, b2 = ttdata.split(many, 0.75, seed=3)
    assert a.names == a2.names and b.names == b2.names
    assert a.n_trials == 15 and b.n_trials == 5 and sorted(a.names + b.names, key=int) == list(many.names)
    assert ttdata.split(many, 0.75, seed=4)[0].names != a.names
    assert ttdata.split(many, 0.01)[0].n_trials == 1 and ttdata.split(many, 1.0)[1].n_trials == 0


def test_concat_repads_and_rejects_duplicate_ids(example):
    a, b = example.select([0, 1]), example.select([2, 3, 4])
    both = ttdata.concat_trials([b, a])
    assert both.names == ("2", "3", "4", "0", "1") and both.max_len == example.max_len
    np.testing.assert_array_equal(both.trial("0").pos, example.trial(0).pos)
    with pytest.raises(ValueError, match="'0' occurs more than once"):
        ttdata.concat_trials([a, a])


def test_trials_are_a_jax_pytree(example):
    import jax
    import jax.numpy as jnp

    jt = example.as_jax()
    assert isinstance(jt.pos, jax.Array)
    leaves = jax.tree_util.tree_leaves(jt)
    assert len(leaves) == 4  # t, pos, mask, lengths; names and source are static

    @jax.jit
    def mean_height(trials):
        return jnp.sum(jnp.where(trials.mask, trials.pos[..., 2], 0.0)) / jnp.sum(trials.mask)

    np.testing.assert_allclose(mean_height(jt), example.pos[..., 2][example.mask].mean(), rtol=1e-6)
    back = jt.to_numpy()
    assert isinstance(back.pos, np.ndarray) and back.names == example.names


def test_import_does_not_load_jax():
    code = "import sys, ttjax.data as data; data.load_trials(data.example_trials_path()); print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
