"""Speed levers of the rigid spider on MJX, one at a time, each with its fidelity against MuJoCo C.

Usage (on the GPU, with the host's CPUs for MuJoCo C):
    python experiments/levers.py --out data/levers_h100.json

Per variant of the simulation settings (MJX unless the variant names the ``warp`` backend): throughput at one batch size (candidate-simulated
seconds per second, median of 3 after a compile), and fidelity: the forward velocity of 8
perturbed walking gaits and 8 random tables over a full evaluation, MJX with the variant against
MuJoCo C with the DEFAULT settings (the physics we claim), against MuJoCo C with the same variant,
and against MuJoCo C with a converged solver (Newton up to 100 iterations: the MJCF's 4 stop short
of convergence, so this is the physics the settings approximate; a variant that changes the model itself, its step,
foot tips, friction cone or integrator, also against converged MuJoCo C of that model), plus the count of candidates
that one side reports unstable (NaN) and the other not.
XLA flags (``XLA_FLAGS``) and the matmul precision (``JAX_DEFAULT_MATMUL_PRECISION``) hold for a
whole process: run the script once per setting; the JSON records the ones it ran under.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

VARIANTS = {
    "default (Newton 4/8, dt 5 ms)": {},
    "scan unroll 4": {"scan_unroll": 4},
    "Newton 2/4": {"solver_iterations": 2, "line_search_iterations": 4},
    "Newton 1/4": {"solver_iterations": 1, "line_search_iterations": 4},
    "dt 10 ms": {"timestep_s": 0.01},
    "Newton 2/4 + unroll 4": {"solver_iterations": 2, "line_search_iterations": 4, "scan_unroll": 4},
    "Newton 30/8 (converged)": {"solver_iterations": 30},
    "MuJoCo Warp (Newton 4/8)": {"mjx_impl": "warp"},
    "MuJoCo Warp, Newton 30/8 (converged)": {"mjx_impl": "warp", "solver_iterations": 30},
    "Newton 8/8": {"solver_iterations": 8},
    "sphere tips": {"foot_tips": "sphere"},
    "Newton 8/8 + sphere tips": {"solver_iterations": 8, "foot_tips": "sphere"},
    "warp backend (Newton 4/8)": {"backend": "warp"},
    "warp backend, Newton 8/8": {"backend": "warp", "solver_iterations": 8},
    "warp backend, Newton 30/8": {"backend": "warp", "solver_iterations": 30},
    "warp, Newton 8/8 + sphere tips": {"backend": "warp", "solver_iterations": 8, "foot_tips": "sphere"},
    "warp, Newton 30/8 + sphere tips": {"backend": "warp", "solver_iterations": 30, "foot_tips": "sphere"},
    "warp, Newton 30/8 + pyramidal": {"backend": "warp", "solver_iterations": 30, "cone": "pyramidal"},
    "warp, Newton 30/8 + implicitfast": {"backend": "warp", "solver_iterations": 30, "integrator": "implicitfast"},
    "warp, Newton 30/8 + dt 10 ms": {"backend": "warp", "solver_iterations": 30, "timestep_s": 0.01},
    "warp, Newton 30/8 + sphere tips + dt 10 ms": {"backend": "warp", "solver_iterations": 30, "foot_tips": "sphere",
                                                   "timestep_s": 0.01},
    "warp, Newton 8/8 + sphere tips + pyramidal": {"backend": "warp", "solver_iterations": 8, "foot_tips": "sphere",
                                                   "cone": "pyramidal"},
    "warp, Newton 8/4 + sphere tips": {"backend": "warp", "solver_iterations": 8, "line_search_iterations": 4,
                                       "foot_tips": "sphere"},
    "warp, Newton 8/8 + sphere tips + dt 10 ms": {"backend": "warp", "solver_iterations": 8, "foot_tips": "sphere",
                                                  "timestep_s": 0.01},
    "warp, Newton 8/8 + sphere tips + pyramidal + dt 10 ms": {"backend": "warp", "solver_iterations": 8,
                                                              "foot_tips": "sphere", "cone": "pyramidal",
                                                              "timestep_s": 0.01},
}
MODEL_LEVERS = ("timestep_s", "foot_tips", "cone", "integrator")
"""Settings that change the physics itself (not only how far the solver gets): a variant with any of them is also
compared with converged MuJoCo C of the same model."""
CONVERGED_ITERATIONS = 100  # a cap the converged reference never reaches: Newton stops at its tolerance first


def fidelity_tables(model, seed: int = 0) -> np.ndarray:
    from spider_mjx.models.rigid import comparison_gaits

    return comparison_gaits(np.random.default_rng(seed), 8, 8, model.control_low, model.control_high)


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    finite = np.isfinite(a) & np.isfinite(b)
    walking = finite[:8]
    rel = np.abs(a[:8] - b[:8])[walking] / np.maximum(np.abs(b[:8][walking]), 1e-3)
    return {"walking_max_abs_error_m_per_s": float(np.abs(a[:8] - b[:8])[walking].max()) if walking.any() else None,
            "walking_max_rel_error": float(rel.max()) if rel.size else None,
            "walking_median_rel_error": float(np.median(rel)) if rel.size else None,
            "random_max_abs_error_m_per_s": float(np.abs(a[8:] - b[8:])[finite[8:]].max()) if finite[8:].any() else None,
            "unstable_disagreements": int(np.sum(np.isfinite(a) != np.isfinite(b)))}


def c_references() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fidelity tables and MuJoCo C's forward velocities of them at the MJCF's settings and converged."""
    from spider_mjx import models

    default = models.load("rigid", backend="mujoco")
    converged = models.load("rigid", backend="mujoco", solver_iterations=CONVERGED_ITERATIONS)
    tables = fidelity_tables(default)
    return (tables, np.asarray(default.evaluate(tables)["forward_velocity"]),
            np.asarray(converged.evaluate(tables)["forward_velocity"]))


def c_convergence(steps: int = 700, seed: int = 0) -> dict:
    """How far the MJCF's solver settings are from converged physics, in MuJoCo C alone (no GPU needed).

    The levers' 16 tables at the MJCF's settings against a converged solver, and the Newton iterations
    MuJoCo C takes when allowed ``CONVERGED_ITERATIONS``, per step of random commands.
    """
    import mujoco

    from spider_mjx import models

    _, c_default, c_converged = c_references()
    converged = models.load("rigid", backend="mujoco", solver_iterations=CONVERGED_ITERATIONS)
    m = converged.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    rng = np.random.default_rng(seed)
    used = []
    for _ in range(steps):
        d.ctrl[:] = rng.uniform(converged.control_low, converged.control_high, m.nu)
        mujoco.mj_step(m, d)
        used.append(int(d.solver_niter[0]))
    return {"default_vs_converged": compare(c_default, c_converged),
            "newton_iterations_used": {"steps": steps, "median": float(np.median(used)),
                                       "p90": float(np.percentile(used, 90)), "max": int(max(used))}}


def main() -> None:
    import jax

    from spider_mjx import bench, files, models

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=16384)
    parser.add_argument("--duration-s", type=float, default=1.5, help="scored seconds of the throughput rows")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--out", type=Path, default=Path("runs/levers.json"))
    parser.add_argument("--fidelity-only", action="store_true",
                        help="skip the throughput rows (fidelity needs no GPU: MuJoCo Warp and MJX run on a CPU too)")
    parser.add_argument("--c-convergence", action="store_true",
                        help="only print how far the MJCF's solver settings are from converged physics in MuJoCo C")
    args = parser.parse_args()
    if args.c_convergence:
        print(json.dumps(c_convergence()))
        return
    unknown = [name for name in args.variants if name not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {list(VARIANTS)}.")
    tables, c_default, c_converged = c_references()
    rows = []
    for name in args.variants:
        settings = dict(VARIANTS[name])
        backend = settings.pop("backend", "mjx")
        row = {"variant": name, "backend": backend, "settings": settings}
        if not args.fidelity_only:
            fast = models.load("rigid", backend=backend, duration_s=args.duration_s, **settings)
            batch = bench.random_tables(fast, args.batch)
            batch = fast.batch_input(batch)
            first, median = bench.timed(lambda t: fast.evaluate(t, validate=False), batch)
            steps = fast.config.simulated_ticks * fast.substeps
            row.update(batch=args.batch, compile_s=first - median, seconds=median,
                       candidate_sim_s_per_s=args.batch * bench.simulated_seconds(fast) / median,
                       physics_steps_per_s=args.batch * steps / median)
        mjx_v = np.asarray(models.load("rigid", backend=backend, **settings).evaluate(tables)["forward_velocity"])
        c_same = np.asarray(models.load("rigid", backend="mujoco", **settings).evaluate(tables)["forward_velocity"])
        row.update(vs_c_default=compare(mjx_v, c_default), vs_c_same_settings=compare(mjx_v, c_same),
                   vs_c_converged=compare(mjx_v, c_converged))
        levers = {k: v for k, v in settings.items() if k in MODEL_LEVERS}
        if levers:
            same_model = models.load("rigid", backend="mujoco", solver_iterations=CONVERGED_ITERATIONS, **levers)
            row["vs_c_converged_same_model"] = compare(mjx_v, np.asarray(same_model.evaluate(tables)["forward_velocity"]))
        print(json.dumps(row), flush=True)
        rows.append(row)
        # XLA flags and the matmul precision are per process: a row says which ones it ran under.
        result = {"device": jax.devices()[0].device_kind, "fidelity_only": args.fidelity_only, "xla_flags": os.environ.get("XLA_FLAGS", ""),
                  "matmul_precision": str(jax.config.jax_default_matmul_precision), "rows": rows}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
