"""Test configuration: float64 everywhere (reference values are checked to 1e-9), shared data paths."""

import importlib.util
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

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
