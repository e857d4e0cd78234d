"""Tests of ttjax.data.checks: bounces found at their closed-form contact, wrong frames warned about with
numbers, the real shared sessions and the package's example pass, rate and dropped frames counted."""

from __future__ import annotations

import numpy as np
import pytest
from trialfiles import example_trials

import ttjax.data as ttdata
from ttjax.data.checks import HEIGHT_TOLERANCE, find_bounces
from ttjax.data.frames import Frame
from ttjax.params import BallParams, TableParams

example = pytest.fixture(example_trials, name="example")
G = BallParams().gravity
PLANE = TableParams().z + BallParams().ball_radius


def _bouncing(tc: float, zc: float, rate: float = 60.0, t0: float = 0.0):
    """A ball falling onto the plane z = zc at time tc and leaving it at 0.8 × its speed (exact parabolas)."""
    t = t0 + np.arange(round(0.65 * rate)) / rate
    vin, vout = -3.0, 2.4
    s = t - tc
    z = np.where(s < 0, zc + vin * s + 0.5 * G * s * s, zc + vout * s + 0.5 * G * s * s)
    return t, np.stack([0.1 * np.ones_like(t), -3.5 + 4.0 * t, z], axis=-1)


def test_bounce_contact_is_the_closed_form_one():
    tc, zc = 0.3123, -0.8765  # between samples 18 and 19 at 60 Hz
    t, pos = _bouncing(tc, zc)
    ((tb, pb),) = find_bounces(t, pos, G)
    assert tb == pytest.approx(tc, abs=1e-9) and pb[2] == pytest.approx(zc, abs=1e-9)
    flight = np.stack([t, -3 + 4 * t, -0.5 + 2 * t + 0.5 * G * t**2], axis=-1)
    assert find_bounces(t, flight, G) == []  # an apex is no bounce


@pytest.mark.parametrize("rate", [60.0, 180.0, 1000.0])
def test_noisy_bounces_are_found_once_at_any_rate(rate):
    rng = np.random.default_rng(1)
    t, pos = _bouncing(0.3123, -0.8765, rate=rate)
    noisy = pos + rng.normal(0, 0.003, pos.shape)  # 3 mm per coordinate
    ((tb, pb),) = find_bounces(t, noisy, G)
    assert abs(tb - 0.3123) < 0.01 and abs(pb[2] + 0.8765) < 0.01


def test_example_and_shared_sessions_pass(example, shared_data):
    assert ttdata.check_geometry(example).warnings == ()
    for name in ("mpi2016_bounce_train.csv", "mpi2016_bounce_train.mat", "mpi2016_flight_train.csv"):
        report = ttdata.check_geometry(ttdata.load_trials(shared_data / name), frame_given=False)  # ttjax frame
        assert report.warnings == (), report.warnings
        assert 60 < report.rate_hz < 65 and report.away == 0 and report.implausible_speed == 0
        assert 1.0 < report.vertical_accel / BallParams().gravity < 1.25  # topspin pulls down
        if "bounce" in name:  # the table top a few cm below the simulator's, within the tolerance
            assert report.n_bounces == 25 and abs(report.bounce_z - PLANE) < HEIGHT_TOLERANCE
            assert report.off_table == 0


def _moved(trials, frame: Frame):
    """``trials`` seen through ``frame`` (a wrong frame config)."""
    return ttdata.make_trials([tr.t for tr in trials], [frame.points(tr.pos) for tr in trials])


@pytest.mark.parametrize("dz", [0.3, -0.3])
def test_a_table_shifted_by_30_cm_is_a_warning(example, dz):
    report = ttdata.check_geometry(_moved(example, Frame(translation=[0, 0, dz])))
    assert report.bounce_z == pytest.approx(PLANE + dz, abs=0.01)
    first = report.warnings[0]
    assert f"{abs(dz):.3f} m {'above' if dz > 0 else 'below'} the table-top plane" in first, first
    if dz < 0:
        assert "% of the samples over the table lie more than" in report.warnings[1]


def test_swapped_axes_and_missing_frame_are_warnings(example):
    swapped = _moved(example, Frame(rotation=[[0, 1, 0], [-1, 0, 0], [0, 0, 1]]))  # x ↔ y
    report = ttdata.check_geometry(swapped, frame_given=False)
    assert report.away == example.n_trials and report.off_table == report.n_bounces == example.n_trials
    text = "\n".join(report.warnings)
    assert f"{example.n_trials} of {example.n_trials} bounces lie outside the table outline" in text
    assert f"{example.n_trials} of {example.n_trials} trials do not fly toward the robot" in text
    assert "no frame config was given" in report.warnings[-1]
    assert "no frame config" not in "\n".join(ttdata.check_geometry(swapped).warnings)  # one was given


@pytest.mark.parametrize("axes", [[[1, 0, 0], [0, 1, 0], [0, 0, -1]], [[1, 0, 0], [0, 0, 1], [0, -1, 0]]])
def test_a_wrong_up_axis_is_a_warning(example, axes):
    report = ttdata.check_geometry(_moved(example, Frame(rotation=axes, translation=[0, 0, -1.8])))
    assert not 0.5 < report.vertical_accel / BallParams().gravity < 1.5
    assert any("vertical acceleration in flight is" in w for w in report.warnings), report.warnings
    assert ttdata.check_geometry(example).vertical_accel == pytest.approx(BallParams().gravity, rel=0.02)


def test_wrong_time_unit_gives_implausible_speeds(example):
    slow = ttdata.make_trials([10 * tr.t for tr in example], [tr.pos for tr in example])  # "ds" read as s
    report = ttdata.check_geometry(slow)
    assert report.implausible_speed == example.n_trials
    assert any("median speed outside [1, 20] m/s" in w for w in report.warnings)


def test_rate_and_dropped_frames_are_counted(example):
    drop = [[5], [5, 6, 7], [], [], [30]]  # 5 frames dropped in 3 gaps
    trials = ttdata.make_trials(
        [np.delete(tr.t, d) for tr, d in zip(example, drop, strict=True)],
        [np.delete(tr.pos, d, axis=0) for tr, d in zip(example, drop, strict=True)],
    )
    report = ttdata.check_geometry(trials)
    assert report.dropped_frames == 5 and report.rate_hz == pytest.approx(60.0, rel=1e-4)  # times in the CSV: 1 µs
    assert report.step_s[2] == pytest.approx(4 / 60, rel=1e-4) and report.warnings == ()
    assert report.to_dict()["step_s"] == list(report.step_s)
