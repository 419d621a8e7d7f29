"""Shared, session-scoped models so each compiled evaluator is built once per test run."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Most of the suite's time is XLA compiling many small programs, each run briefly: without LLVM's optimisations they
# compile faster than the time they lose (docs/performance.md, "The test suite"). Every program of a test run is compiled the same way, so the
# comparisons between them (backends, devices, resumes) hold as at full optimisation; a subprocess given its own
# XLA_FLAGS compiles with those.
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import contextlib  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402

# Tests build the same computations many times (every run compiles its chunk afresh): a compilation cache lets an
# identical one load instead of compiling again, however short its compile. Each test process (pytest-xdist's workers
# run the test files in parallel, see pyproject.toml) has its own, which lives and dies with it: a shared one has to
# lock its files and is slower (docs/performance.md).
_CACHE = tempfile.TemporaryDirectory(prefix="spider_mjx_jax_cache_")
jax.config.update("jax_compilation_cache_dir", _CACHE.name)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

import numpy as np
import pytest

from spider_mjx.viz import gl

gl.use_headless_gl()  # MuJoCo reads MUJOCO_GL once, when first imported (below)

from spider_mjx import models  # noqa: E402
from spider_mjx.legs import TETRAPOD_B  # noqa: E402


@pytest.fixture(scope="session")
def pointmass():
    """The point-mass spider scored over 2 s straight after the settle (shorter than the default, same physics)."""
    return models.load("pointmass", duration_s=2.0, warmup_s=0.0)


@pytest.fixture(scope="session")
def pointmass_long():
    """The point-mass spider scored over 10 s straight after the settle."""
    return models.load("pointmass", duration_s=10.0, warmup_s=0.0)


def tetrapod_angles(model, direction=1.0, values=100):
    """Alternating-tetrapod joint angles (8, 4, V): swing forward lifted (direction=1) or lowered (-1)."""
    lim = np.asarray(model.geometry.limit)
    t = np.arange(values) / values
    group = np.isin(np.arange(8), TETRAPOD_B).astype(int)  # L1 L3 R2 R4 against L2 L4 R1 R3
    phase = np.pi * group[:, None] + 2 * np.pi * t[None]
    theta = np.zeros((8, 4, values), np.float32)
    theta[:, 1] = 0.8 * lim[:, 1:2] * np.sin(phase)
    theta[:, 0] = direction * 0.8 * lim[:, 0:1] * np.cos(phase)
    return theta


def table_from_angles(model, theta):
    commands = np.asarray(model.command_for_angle(np.moveaxis(theta, -1, 0)))  # (V, 8, 4)
    return np.moveaxis(commands, 0, -1).reshape(model.control_shape)


@pytest.fixture(scope="session")
def rigid_c():
    """The rigid spider on MuJoCo C (the CPU default)."""
    return models.load("rigid", backend="mujoco")


@pytest.fixture(scope="session")
def rigid_mjx():
    """The rigid spider on MJX (compiled once for the session)."""
    return models.load("rigid", backend="mjx")


@contextlib.contextmanager
def compiles_during():
    """Collects the name of every JAX compile event while the block runs (a list, filled as they happen)."""
    compiles = []

    def listen(event, seconds, **kwargs):
        if event.startswith("/jax/core/compile/"):
            compiles.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield compiles
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
