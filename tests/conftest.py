"""Test configuration: float64 everywhere (reference values are checked to 1e-9), shared data paths."""

import importlib.util
import os
import shutil
import tempfile
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

_CACHE_ENV = "TTJAX_TEST_COMPILATION_CACHE"
"""A folder for one test session's compiled programs, made by the controlling process and shared by the
xdist workers, so a program two test files compile (the same planner at the same shapes) compiles once.
The folder is new for every session and removed at its end: nothing carries over between runs."""


def pytest_configure(config):
    if not hasattr(config, "workerinput") and _CACHE_ENV not in os.environ:
        os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="ttjax-test-xla-")
        config._ttjax_cache_owner = True  # noqa: SLF001 (pytest's config object carries plugin state)
    if os.environ.get(_CACHE_ENV):
        jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def pytest_unconfigure(config):
    if getattr(config, "_ttjax_cache_owner", False):
        shutil.rmtree(os.environ.pop(_CACHE_ENV), ignore_errors=True)


TEST_DATA = Path(__file__).parent / "data"
SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture
def shared_data() -> Path:
    """The recorded ball trials of ../shared/data; skips where the folder is absent (e.g. a bare clone)."""
    path = SHARED / "data"
    if not path.is_dir():
        pytest.skip(f"recorded data not present at {path} (only the project's own fixtures are available)")
    return path


@pytest.fixture
def example_generator():
    """tests/data/make_example_trials.py as a module: how ``ttjax.data.trials.example_trials_path()`` was made (its
    true ball parameters, rebound factors, noise)."""
    spec = importlib.util.spec_from_file_location("make_example_trials", TEST_DATA / "make_example_trials.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
