#!/usr/bin/env python3
"""Peer benchmark: OpenSim 4.6 simulating the closed FES-cycling model (18 Millard muscles, the
legs on a crank) under excitations that change every 100 ms.

StimLoop compares its own cycling simulator's speed against this number, measured in the same
run on the same machine (`stimloop bench sim --plant cycling --compare-opensim`).

Workload: benches/data/fes_cycling_closed.osim, OpenSim's default Runge-Kutta-Merson integrator
at accuracy 1e-6 (the accuracy of the fidelity reference runs), restarted every 100 ms when the
six stimulated muscles' excitations change (seeded pseudo-random levels: each muscle off half the
time, else 0..0.6, as StimLoop's workload); every other muscle at 0.01, fatigue not modelled.

Usage:
    ~/.cache/stimloop/tools-venv/bin/python benches/opensim_cycling.py [--seconds 10] [--seed 0]
Prints one JSON line on stdout: {"engine": "opensim", "realtime_factor": ..., ...}.
Needs `pip install opensim==4.6 numpy` (see tests/reference/requirements.txt).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import opensim as osim

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "reference"))
from opensim_cycling import Cycling  # noqa: E402

PERIOD_S = 0.1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=os.path.join(HERE, "data", "fes_cycling_closed.osim"))
    args = ap.parse_args()
    osim.Logger.setLevelString("error")
    rng = np.random.default_rng(args.seed)
    periods = int(round(args.seconds / PERIOD_S))
    levels = np.where(rng.uniform(size=(periods, 6)) < 0.5, 0.01,
                      rng.uniform(0.01, 0.6, size=(periods, 6)))
    model = Cycling(args.model)
    state = model.initial_state(list(levels[0]))
    start = time.perf_counter()
    for k in range(periods):
        state = osim.State(state)
        model.set_excitations(list(levels[k]))
        manager = osim.Manager(model.model)
        manager.setIntegratorAccuracy(1e-6)
        manager.initialize(state)
        state = manager.integrate((k + 1) * PERIOD_S)
    wall = time.perf_counter() - start
    print(json.dumps({"engine": "opensim", "version": osim.__version__,
                      "simulated_s": periods * PERIOD_S, "wall_s": wall,
                      "realtime_factor": periods * PERIOD_S / wall}))


if __name__ == "__main__":
    main()
