#!/usr/bin/env python3
"""Peer benchmark: MuJoCo stepping MyoSuite's 6-muscle elbow under time-varying controls.

StimLoop compares its own simulator's speed against this number, measured in the
same run on the same machine.

Workload: benches/data/mujoco_myoelbow_nomesh.xml, 2 ms timestep, one thread. The
six muscle controls (data.ctrl) follow a piecewise-constant pattern that changes
every 100 ms (50 substeps), drawn once from a seeded generator before timing, so a
run is deterministic and comparable to a controlled FES simulation.

Two timings per repeat (each repeat restarts from the model's initial state):
  * step only:    wall time inside mujoco.mj_step(model, data, nstep=substeps)
  * with control: the whole loop, including the Python work of setting data.ctrl

The headline numbers (steps_per_s, realtime_factor) are the step-only median over
the repeats; the best repeat and the with-control figures are reported alongside.
realtime_factor = simulated seconds per wall-clock second.

Usage:
    ~/.cache/stimloop/tools-venv/bin/python benches/mujoco_elbow.py [--seconds 60]
        [--repeats 5] [--control-period 0.1] [--seed 0] [--xml PATH]

Prints exactly one JSON line on stdout, e.g.
    {"engine": "mujoco", "version": "...", "timestep_s": 0.002, "steps_per_s": ..., ...}
For a steadier figure on a busy machine, pin it to one core: `taskset -c 1 python ...`.
Needs `pip install mujoco numpy` (see tests/reference/requirements.txt).
"""

import argparse
import json
import math
import os
import statistics
import sys
import time

# One thread for any numerical library; MuJoCo's mj_step itself is single-threaded
# unless a thread pool is attached to mjData, which this script never does.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

TIMESTEP_S = 0.002
DEFAULT_XML = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "mujoco_myoelbow_nomesh.xml")


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per repeat (default 60)")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats (default 5)")
    p.add_argument("--control-period", type=float, default=0.1, help="seconds between control changes (default 0.1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the control pattern (default 0)")
    p.add_argument("--xml", default=DEFAULT_XML, help="MuJoCo model file")
    args = p.parse_args(argv)
    if args.seconds <= 0 or args.repeats < 1 or args.control_period <= 0:
        p.error("--seconds and --control-period must be > 0, --repeats >= 1")
    return args


def control_pattern(model, n_blocks, seed):
    """One row of controls per control period, uniform within each actuator's ctrlrange."""
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    rng = np.random.default_rng(seed)
    return lo + (hi - lo) * rng.random((n_blocks, model.nu))


def run_once(model, data, pattern, blocks):
    """Simulate once from the initial state; return (step-only s, whole-loop s)."""
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    step = mujoco.mj_step
    clock = time.perf_counter
    ctrl = data.ctrl
    step_s = 0.0
    t_loop = clock()
    for k, n in enumerate(blocks):
        ctrl[:] = pattern[k]
        t0 = clock()
        step(model, data, n)
        step_s += clock() - t0
    loop_s = clock() - t_loop
    return step_s, loop_s


def main(argv=None):
    args = parse_args(argv)
    model = mujoco.MjModel.from_xml_path(args.xml)
    xml_timestep = float(model.opt.timestep)
    model.opt.timestep = TIMESTEP_S
    data = mujoco.MjData(model)

    substeps = round(args.control_period / TIMESTEP_S)
    if substeps < 1 or not math.isclose(substeps * TIMESTEP_S, args.control_period, rel_tol=1e-9):
        sys.exit(f"control period {args.control_period} s is not a whole number of {TIMESTEP_S} s steps")
    total_steps = round(args.seconds / TIMESTEP_S)
    blocks = [substeps] * (total_steps // substeps)
    if total_steps % substeps:
        blocks.append(total_steps % substeps)
    simulated_s = total_steps * TIMESTEP_S
    pattern = control_pattern(model, len(blocks), args.seed)

    # Warm-up (caches, lazy allocations), then timed repeats from the same initial state.
    run_once(model, data, pattern, blocks[: max(1, len(blocks) // 10)])
    step_times, loop_times, final_qpos = [], [], []
    for _ in range(args.repeats):
        step_s, loop_s = run_once(model, data, pattern, blocks)
        step_times.append(step_s)
        loop_times.append(loop_s)
        final_qpos.append(data.qpos.copy())
    deterministic = all(np.array_equal(final_qpos[0], q) for q in final_qpos[1:])

    step_med, step_best = statistics.median(step_times), min(step_times)
    loop_med = statistics.median(loop_times)
    result = {
        "engine": "mujoco",
        "version": mujoco.__version__,
        "timestep_s": TIMESTEP_S,
        "steps_per_s": round(total_steps / step_med, 1),
        "realtime_factor": round(simulated_s / step_med, 2),
        "steps_per_s_best": round(total_steps / step_best, 1),
        "realtime_factor_best": round(simulated_s / step_best, 2),
        "steps_per_s_with_control": round(total_steps / loop_med, 1),
        "realtime_factor_with_control": round(simulated_s / loop_med, 2),
        "statistic": "median",
        "repeats": args.repeats,
        "simulated_s": simulated_s,
        "steps_per_repeat": total_steps,
        "control_period_s": args.control_period,
        "substeps_per_control": substeps,
        "actuators": model.nu,
        "dof": model.nv,
        "xml_timestep_s": xml_timestep,
        "threads": 1,
        "deterministic": deterministic,
        "final_qpos": [float(x) for x in final_qpos[0]],
        "seed": args.seed,
    }
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
