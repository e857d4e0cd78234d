"""Recorded ball trials: loading (CSV, NPZ, MAT, HDF5), frames and units, validation, padding, splitting,
outliers. Also holds the package's example recording (``example_trials.csv``).

Modules: :mod:`~ttjax.data.trials` (the ``Trials`` container, checks, padding, splitting),
:mod:`~ttjax.data.frames` (frames and units), :mod:`~ttjax.data.files` (load and save by extension) with
:mod:`~ttjax.data.formats` (one module per file format), :mod:`~ttjax.data.outliers`,
:mod:`~ttjax.data.errors` (``DataError``), :mod:`~ttjax.data.layout` (where a lab's file keeps its
trials), :mod:`~ttjax.data.checks` (geometry checks of a session), :mod:`~ttjax.data.resample` (for
experiments only). Importing ``ttjax.data`` does not import JAX.
"""

from ttjax.data.checks import GeometryReport, check_geometry
from ttjax.data.errors import DataError
from ttjax.data.files import load_many, load_sessions, load_trials, save_trials
from ttjax.data.frames import Frame, frame_from_dict, load_frame
from ttjax.data.layout import Layout, load_layout
from ttjax.data.outliers import count_outliers, flag_outliers
from ttjax.data.resample import resample
from ttjax.data.trials import Trial, Trials, concat_trials, example_trials_path, make_trials, split

__all__ = [
    "DataError",
    "Trial",
    "Trials",
    "Frame",
    "load_trials",
    "load_many",
    "save_trials",
    "make_trials",
    "concat_trials",
    "split",
    "flag_outliers",
    "count_outliers",
    "Layout",
    "load_layout",
    "load_sessions",
    "check_geometry",
    "GeometryReport",
    "resample",
    "load_frame",
    "frame_from_dict",
    "example_trials_path",
]
