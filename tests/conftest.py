"""How the tests compile (fast, or as in production for `production_compiler` tests) and shared, session-scoped models
so each compiled evaluator is built once per test run."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Most of the suite's time is XLA compiling many small programs, each run briefly: without LLVM's optimisations, and
# with XLA's CPU code generation from before its fusion emitters, they compile in about 60% of the time
# (docs/performance.md, "The test suite"). Every program of a test run is compiled the same way, so comparisons
# between runs of one program (resumes, interrupted runs) hold as in production. The bits of two differently laid
# out programs (a batch and its micro-batches, a group alone and among others, MuJoCo C and MJX) do depend on the code
# generation: tests of those are marked `production_compiler` and run in a child process compiled by XLA's default
# one (PRODUCTION_COMPILER, below). A subprocess given its own XLA_FLAGS compiles with those.
PRODUCTION_COMPILER = os.environ.get("SPIDER_MJX_TEST_COMPILER") == "production"
_FAST_COMPILE = "--xla_backend_optimization_level=0" + ("" if PRODUCTION_COMPILER else
                                                        " --xla_cpu_use_fusion_emitters=false")
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FAST_COMPILE).strip()

import contextlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import xml.etree.ElementTree as ElementTree  # noqa: E402
from pathlib import Path  # noqa: E402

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
from spider_mjx.legs import SPIDER  # noqa: E402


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
    group = np.isin(np.arange(8), SPIDER.alternating[1]).astype(int)  # L1 L3 R2 R4 against L2 L4 R1 R3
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


_CHILD_OUTCOMES: dict[str, tuple[str, str]] = {}
"""nodeid -> (outcome, message) of the `production_compiler` tests a child process has run."""


def _junit_outcomes(report: Path) -> dict[str, tuple[str, str]]:
    """Test name -> (raw outcome, message) of a pytest JUnit XML report: passed, failure, error or skipped.

    Raw: the child's xfail marks judged its outcomes, the parent's judge them again, so an expected failure reads as
    the failure it was and a strict unexpected pass as the pass it was."""
    outcomes = {}
    for case in ElementTree.parse(report).getroot().iter("testcase"):
        found = next((f for f in (case.find(tag) for tag in ("failure", "error", "skipped")) if f is not None), None)
        if found is None:
            outcomes[case.get("name")] = ("passed", "")
            continue
        outcome, message = found.tag, f"{found.get('message', '')}\n{found.text or ''}"
        if outcome == "skipped" and found.get("type") == "pytest.xfail":
            outcome = "failure"
        elif outcome == "failure" and message.startswith("[XPASS(strict)]"):
            outcome = "passed"
        outcomes[case.get("name")] = (outcome, message)
    return outcomes


def _run_in_production_compiler(item) -> tuple[str, str]:
    """Run the `production_compiler` tests of ``item``'s module selected in this session in one child pytest,
    compiled by XLA's default CPU code generation; ``item``'s (outcome, message)."""
    if item.nodeid not in _CHILD_OUTCOMES:
        module = [i for i in item.session.items if i.path == item.path and i.get_closest_marker("production_compiler")]
        with tempfile.TemporaryDirectory(prefix="spider_mjx_production_compiler_") as where:
            report = Path(where) / "report.xml"
            env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
            user_flags = [f for f in os.environ["XLA_FLAGS"].split() if f not in _FAST_COMPILE.split()]
            env.update(SPIDER_MJX_TEST_COMPILER="production", XLA_FLAGS=" ".join(user_flags))
            try:
                done = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:xdist", "-p", "no:cacheprovider",
                                       "-o", "addopts=", "-q", "--junitxml", str(report), *(i.nodeid for i in module)],
                                      cwd=item.config.rootpath, env=env, capture_output=True, text=True, timeout=1800)
                said = (f"the child pytest (exit {done.returncode}) did not report it:\n"
                        f"{done.stdout[-3000:]}{done.stderr[-3000:]}")
            except subprocess.TimeoutExpired:
                said = "the child pytest ran past 30 minutes"
            by_name = _junit_outcomes(report) if report.exists() else {}
            _CHILD_OUTCOMES.update((i.nodeid, by_name[i.name]) for i in module if i.name in by_name)
        for i in module:
            _CHILD_OUTCOMES.setdefault(i.nodeid, ("error", said))
    return _CHILD_OUTCOMES[item.nodeid]


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """A `production_compiler` test runs in a child process compiled as in production (see the top of this file)."""
    if PRODUCTION_COMPILER or pyfuncitem.get_closest_marker("production_compiler") is None:
        return None
    outcome, message = _run_in_production_compiler(pyfuncitem)
    if outcome == "skipped":
        pytest.skip(message)
    if outcome != "passed":
        pytest.fail(f"in a child process compiled by XLA's default CPU code generation:\n{message}", pytrace=False)
    return True
