#!/usr/bin/env python3
"""Generate the OpenSim 4.6 reference data that StimLoop's arm simulator is validated against.

What it writes (default out dir: tests/data/opensim):
  * <name>.excitation.csv  header t,TRIlong,TRIlat,TRImed,BIClong,BICshort,BRA; each row's
                           excitations hold from its t until the next row's t (zero-order hold),
                           the first row is at t=0.
  * <name>.csv             the OpenSim forward simulation, one row every 10 ms from t=0.010:
                           t,elbow_rad,elbow_rad_s,a_<M>...,F_<M>... (F = tendon force, N).
  * runs.json              every run: name, plant ("vertical-arm" with gravity / "horizontal-arm"
                           without), q0_rad, duration_s (plus a one-line description).
  * arm26_geometry_1deg.csv  elbow 0..130 deg every 1 deg (shoulder 0): each muscle's
                           musculotendon length (m) and moment arm about the elbow (m).
The two OpenSim runs shipped in the reference data directory are copied in unchanged (with
excitation files written for them) after checking that this script reproduces them.

Simulation conventions (the ones that reproduce the shipped reference runs to rounding):
arm26 with Millard2012EquilibriumMuscle defaults (fiber damping 0.1, compliant tendon);
shoulder coordinate locked at 0; elbow starts at q0 with zero speed; every muscle's initial
activation is 0.01 (its minimum); fibre lengths start in equilibrium (Model.equilibrateMuscles)
at t=0; gravity (0,-9.8066,0) for the vertical arm, set to zero for the horizontal arm;
excitations come from a PrescribedController with Constant functions; OpenSim's default
Runge-Kutta-Merson integrator with accuracy 1e-6, advanced with Manager.integrate to every
10 ms output time. When the excitations change, the integrator is restarted at that instant.

Run from the repository root (needs tests/reference/requirements.txt installed):
    ~/.cache/stimloop/tools-venv/bin/python tests/reference/opensim_runs.py \
        [--model ../shared/reference/data/arm26_millard.osim] [--out tests/data/opensim]
The output is deterministic: rerunning it regenerates the same files.
"""

import argparse
import json
import math
import os
import shutil
import sys

import numpy as np
import opensim as osim

MUSCLES = ["TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"]
COLUMNS = (["t", "elbow_rad", "elbow_rad_s"] + ["a_" + m for m in MUSCLES]
           + ["F_" + m for m in MUSCLES])
DT_OUT = 0.01            # output period (s)
ACCURACY = 1e-6          # integrator accuracy that reproduces the shipped runs
INITIAL_ACTIVATION = 0.01
PLANTS = {"vertical-arm": True, "horizontal-arm": False}   # plant -> gravity on?

# Reference runs shipped with the model: name -> (plant, q0, constant excitations, duration).
REFERENCE_RUNS = {
    "arm26_millard_vertical_flex0.05": ("vertical-arm", 0.0, [0.01] * 3 + [0.05] * 3, 2.0),
    "arm26_millard_horizontal_cocon0.2_q0_1rad": ("horizontal-arm", 1.0, [0.2] * 6, 2.0),
}


# ----------------------------------------------------------------------------------------------
# Excitation schedules: lists of (t, [six excitations]) rows, zero-order hold.

def groups(tri, bic):
    """Six excitations with the triceps heads at `tri` and the biceps group at `bic`."""
    return [tri] * 3 + [bic] * 3


def schedule_from_levels(period, levels):
    """levels: list of (tri, bic) pairs, one per `period` seconds."""
    rows = []
    for k, (tri, bic) in enumerate(levels):
        exc = groups(tri, bic)
        if not rows or rows[-1][1] != exc:
            rows.append((round(k * period, 6), exc))
    return rows


def ramp_levels(start, stop, n):
    return [start + (stop - start) * k / (n - 1) for k in range(n)]


def build_runs():
    """The generated runs: name -> dict(plant, q0, duration, schedule, description).

    OpenSim does not enforce the 0..130 deg elbow range, so every run is chosen to stay
    inside about 5..125 deg. The arm is fast and strongly bistable: with the triceps at
    0.01 the vertical arm only balances against gravity for biceps 0.02..0.09 (25..105 deg);
    higher drive needs triceps co-contraction, which keeps the arm on its flexed branch
    (about 105..125 deg). Without gravity the arm falls into hyperextension below roughly
    70 deg, so the horizontal runs start flexed and keep biceps/triceps at 0.6..1.2."""
    runs = {}

    def add(name, plant, q0, duration, schedule, description):
        runs[name] = dict(plant=plant, q0=q0, duration=duration, schedule=schedule,
                          description=description)

    # Vertical arm (gravity), triceps at 0.01: the biceps group balances gravity.
    lv = [0.03, 0.06, 0.09, 0.045, 0.075, 0.035, 0.085, 0.05]
    add("vert_bic_steps", "vertical-arm", 0.5, 6.0,
        schedule_from_levels(0.75, [(0.01, b) for b in lv]),
        "vertical, biceps group steps 0.03..0.09 every 0.75 s, triceps 0.01")

    up = [round(b, 4) for b in ramp_levels(0.02, 0.09, 25)]
    add("vert_bic_ramp", "vertical-arm", 0.3, 5.0,
        schedule_from_levels(0.1, [(0.01, b) for b in up + up[::-1]]),
        "vertical, biceps group staircase ramp 0.02->0.09->0.02 in 0.1 s steps, triceps 0.01")

    sine = [round(0.055 + 0.035 * math.sin(2 * math.pi * 0.4 * k * 0.1), 4) for k in range(50)]
    add("vert_bic_sine", "vertical-arm", 0.6, 5.0,
        schedule_from_levels(0.1, [(0.01, b) for b in sine]),
        "vertical, biceps group 0.055+0.035 sin(2 pi 0.4 t), zero-order hold 0.1 s")

    rng = np.random.default_rng(26)
    lv = [(round(float(rng.uniform(0.01, 0.03)), 3), round(float(rng.uniform(0.02, 0.09)), 3))
          for _ in range(50)]
    add("vert_random", "vertical-arm", 0.8, 5.0, schedule_from_levels(0.1, lv),
        "vertical, random levels every 0.1 s: biceps 0.02..0.09, triceps 0.01..0.03")

    sch = [(0.0, groups(0.01, 0.05))]
    for i, amp in enumerate([0.15, 0.2, 0.25, 0.3, 0.2]):
        sch += [(i + 0.5, groups(0.01, amp)), (i + 0.6, groups(0.01, 0.05))]
    add("vert_bic_pulses", "vertical-arm", 0.8, 5.0, sch,
        "vertical, biceps group 0.05 with 0.1 s pulses to 0.15..0.3 every 1 s, triceps 0.01")

    # Vertical arm, high drive with triceps co-contraction (flexed branch).
    cc = [(0.2, 0.28), (0.5, 0.5), (1.0, 0.9), (1.0, 1.0), (0.7, 0.75), (0.5, 0.45), (0.8, 0.8),
          (0.3, 0.3)]
    add("vert_cocon_high", "vertical-arm", 1.6, 6.0, schedule_from_levels(0.75, cc),
        "vertical, triceps/biceps co-contraction 0.2..1.0 every 0.75 s")

    rng = np.random.default_rng(27)
    lv = []
    for _ in range(25):
        bic = float(rng.uniform(0.4, 1.0))
        lv.append((round(min(1.0, bic * float(rng.uniform(0.85, 1.1))), 3), round(bic, 3)))
    add("vert_cocon_random", "vertical-arm", 1.7, 5.0, schedule_from_levels(0.2, lv),
        "vertical, random co-contraction every 0.2 s: biceps 0.4..1.0, triceps 0.85..1.1 x")

    # Horizontal arm (no gravity): antagonist balance sets the angle.
    lv = [(0.3, 0.3), (0.3, 0.2), (0.3, 0.3), (0.2, 0.3), (0.5, 0.35), (0.5, 0.6), (0.8, 0.55),
          (0.8, 0.9), (0.6, 0.6), (0.3, 0.25)]
    add("horiz_alternate", "horizontal-arm", 1.5, 5.0, schedule_from_levels(0.5, lv),
        "horizontal, alternating biceps/triceps dominance over co-contraction, every 0.5 s")

    base = [round(b, 4) for b in ramp_levels(0.1, 1.0, 30)]
    add("horiz_cocon_ramp", "horizontal-arm", 1.2, 4.0,
        schedule_from_levels(0.1, [(b, round(0.75 * b, 4)) for b in base] + [(1.0, 0.75)] * 10),
        "horizontal, co-contraction ramp triceps 0.1->1.0, biceps 0.75 x, 0.1 s steps, held")

    lv = [(0.5, b) for b in [0.32, 0.4, 0.5, 0.55, 0.45, 0.35, 0.31, 0.42, 0.52, 0.38]]
    add("horiz_bic_vs_tri", "horizontal-arm", 1.6, 5.0, schedule_from_levels(0.5, lv),
        "horizontal, triceps 0.5 held, biceps steps 0.31..0.55 every 0.5 s")

    rng = np.random.default_rng(62)
    lv = []
    for _ in range(50):
        tri = float(rng.uniform(0.1, 1.0))
        lv.append((round(tri, 3), round(min(1.0, tri * float(rng.uniform(0.62, 1.1))), 3)))
    add("horiz_random", "horizontal-arm", 1.3, 5.0, schedule_from_levels(0.1, lv),
        "horizontal, random every 0.1 s: triceps 0.1..1.0, biceps 0.62..1.1 x triceps")
    return runs


# ----------------------------------------------------------------------------------------------
# OpenSim.

class Arm:
    """arm26 with a PrescribedController holding one Constant excitation per muscle."""

    def __init__(self, model_path, gravity):
        self.model = osim.Model(model_path)
        if not gravity:
            self.model.setGravity(osim.Vec3(0, 0, 0))
        ctrl = osim.PrescribedController()
        ctrl.setName("excitations")
        for name in MUSCLES:
            ctrl.addActuator(self.model.getMuscles().get(name))
            ctrl.prescribeControlForActuator(name, osim.Constant(INITIAL_ACTIVATION))
        self.model.addController(ctrl)
        for name in MUSCLES:
            self.muscle(name).set_default_activation(INITIAL_ACTIVATION)
        self.model.getCoordinateSet().get("r_shoulder_elev").set_locked(True)
        self.state = self.model.initSystem()
        self.ctrl = osim.PrescribedController.safeDownCast(
            self.model.getControllerSet().get("excitations"))
        self.elbow = self.model.getCoordinateSet().get("r_elbow_flex")
        self.shoulder = self.model.getCoordinateSet().get("r_shoulder_elev")
        self.muscles = [self.muscle(name) for name in MUSCLES]

    def muscle(self, name):
        return osim.Millard2012EquilibriumMuscle.safeDownCast(self.model.getMuscles().get(name))

    def set_excitations(self, exc):
        # The controller's functions follow its actuator order (= MUSCLES); simulate() checks
        # the model's controls after every change.
        funcs = self.ctrl.get_ControlFunctions()
        for i in range(len(MUSCLES)):
            osim.Constant.safeDownCast(funcs.get(i)).setValue(float(exc[i]))

    def controls(self, state):
        self.model.realizeVelocity(state)
        c = self.model.getControls(state)
        return [c.get(i) for i in range(c.size())]

    def initial_state(self, q0, exc0):
        s = osim.State(self.state)
        s.setTime(0.0)
        self.set_excitations(exc0)
        self.shoulder.setValue(s, 0.0)
        self.shoulder.setSpeedValue(s, 0.0)
        self.elbow.setValue(s, q0)
        self.elbow.setSpeedValue(s, 0.0)
        for mu in self.muscles:
            mu.setActivation(s, INITIAL_ACTIVATION)
        self.model.equilibrateMuscles(s)
        return s

    def row(self, s):
        self.model.realizeDynamics(s)
        return ([s.getTime(), self.elbow.getValue(s), self.elbow.getSpeedValue(s)]
                + [mu.getActivation(s) for mu in self.muscles]
                + [mu.getTendonForce(s) for mu in self.muscles])


def simulate(model_path, plant, q0, duration, schedule, probe=None):
    """Forward simulation; returns an array with COLUMNS, one row every DT_OUT from DT_OUT.

    probe(arm, state) is called at every output time if given (for diagnostics)."""
    arm = Arm(model_path, PLANTS[plant])
    s = arm.initial_state(q0, schedule[0][1])
    n_out = int(round(duration / DT_OUT))
    change_steps = {int(round(t / DT_OUT)): exc for t, exc in schedule[1:]}
    for t, _ in schedule:
        if abs(t / DT_OUT - round(t / DT_OUT)) > 1e-9:
            raise ValueError("excitation change times must be multiples of %g s" % DT_OUT)
    mgr = None
    rows = []
    for k in range(1, n_out + 1):
        if mgr is None or (k - 1) in change_steps:
            s = osim.State(s)    # own copy: the old manager's state dies with it
            if (k - 1) in change_steps:
                arm.set_excitations(change_steps[k - 1])
            mgr = osim.Manager(arm.model)
            mgr.setIntegratorAccuracy(ACCURACY)
            mgr.initialize(s)
            expected = schedule[0][1] if k == 1 else change_steps[k - 1]
            got = arm.controls(s)
            if max(abs(a - b) for a, b in zip(got, expected)) > 1e-12:
                raise RuntimeError("controller did not take the new excitations")
        s = mgr.integrate(k * DT_OUT)
        rows.append(arm.row(s))
        if probe is not None:
            probe(arm, s)
    return np.array(rows)


def geometry_table(model_path):
    arm = Arm(model_path, True)
    s = osim.State(arm.state)
    arm.shoulder.setValue(s, 0.0)
    rows = []
    for deg in range(0, 131):
        arm.elbow.setValue(s, math.radians(deg))
        arm.model.realizePosition(s)
        r = [deg]
        for mu in arm.muscles:
            r += [mu.getLength(s), mu.computeMomentArm(s, arm.elbow)]
        rows.append(r)
    return rows


# ----------------------------------------------------------------------------------------------
# Output.

def fmt(v, digits):
    v = round(float(v), digits) + 0.0     # + 0.0 turns -0.0 into 0.0
    return "%.*f" % (digits, v)


def write_result(path, data):
    digits = [3, 6, 6] + [5] * 6 + [3] * 6   # as in the shipped reference runs
    with open(path, "w", newline="\n") as f:
        f.write(",".join(COLUMNS) + "\n")
        for r in data:
            f.write(",".join(fmt(v, d) for v, d in zip(r, digits)) + "\n")


def write_excitation(path, schedule):
    with open(path, "w", newline="\n") as f:
        f.write("t," + ",".join(MUSCLES) + "\n")
        for t, exc in schedule:
            f.write(fmt(t, 3) + "," + ",".join("%.6g" % e for e in exc) + "\n")


def read_csv(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def main(argv=None):
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(
        repo, "..", "shared", "reference", "data", "arm26_millard.osim"))
    ap.add_argument("--out", default=os.path.join(repo, "tests", "data", "opensim"))
    ap.add_argument("--only", nargs="*", help="generate only these runs (debugging)")
    args = ap.parse_args(argv)
    osim.Logger.setLevelString("error")
    model_path = os.path.abspath(args.model)
    ref_dir = os.path.dirname(model_path)
    os.makedirs(args.out, exist_ok=True)

    index = []
    worst = 0.0
    # Reference runs: reproduce, check, then copy the shipped files.
    for name, (plant, q0, exc, duration) in REFERENCE_RUNS.items():
        schedule = [(0.0, exc)]
        src = os.path.join(ref_dir, name + ".csv")
        header, ref = read_csv(src)
        if header != COLUMNS:
            sys.exit("unexpected columns in %s" % src)
        if args.only is None or name in args.only:
            sim = simulate(model_path, plant, q0, duration, schedule)
            err = np.abs(sim - ref).max(axis=0)
            print("%-44s reproduced: max |d elbow_rad| %.2e rad, |d elbow_rad_s| %.2e rad/s, "
                  "|d a| %.1e, |d F| %.3f N" % (name, err[1], err[2], err[3:9].max(),
                                               err[9:].max()))
            worst = max(worst, err[1])
        shutil.copyfile(src, os.path.join(args.out, name + ".csv"))
        write_excitation(os.path.join(args.out, name + ".excitation.csv"), schedule)
        index.append(dict(name=name, plant=plant, q0_rad=q0, duration_s=duration,
                          description="OpenSim reference run shipped with the model (copied)"))
    if worst > 1e-3:
        sys.exit("reference runs not reproduced (max elbow error %.3g rad)" % worst)

    for name, run in build_runs().items():
        if args.only is not None and name not in args.only:
            index.append(dict(name=name, plant=run["plant"], q0_rad=run["q0"],
                              duration_s=run["duration"], description=run["description"]))
            continue
        data = simulate(model_path, run["plant"], run["q0"], run["duration"], run["schedule"])
        write_result(os.path.join(args.out, name + ".csv"), data)
        write_excitation(os.path.join(args.out, name + ".excitation.csv"), run["schedule"])
        exc = np.array([e for _, e in run["schedule"]])
        deg = np.degrees(data[:, 1])
        print("%-22s %-14s q0 %.2f  biceps %.2f..%.2f  triceps %.2f..%.2f  elbow %.1f..%.1f deg"
              % (name, run["plant"], run["q0"], exc[:, 3:].min(), exc[:, 3:].max(),
                 exc[:, :3].min(), exc[:, :3].max(), min(deg.min(), math.degrees(run["q0"])),
                 deg.max()))
        if deg.min() < 5.0 or deg.max() > 125.0:
            print("  WARNING: %s leaves the 5..125 deg band" % name)
        index.append(dict(name=name, plant=run["plant"], q0_rad=run["q0"],
                          duration_s=run["duration"], description=run["description"]))

    with open(os.path.join(args.out, "runs.json"), "w", newline="\n") as f:
        json.dump(index, f, indent=2)
        f.write("\n")

    with open(os.path.join(args.out, "arm26_geometry_1deg.csv"), "w", newline="\n") as f:
        f.write("elbow_deg," + ",".join("%s_Lmtu,%s_momarm" % (m, m) for m in MUSCLES) + "\n")
        for r in geometry_table(model_path):
            f.write("%d," % r[0] + ",".join(fmt(v, 6) for v in r[1:]) + "\n")


if __name__ == "__main__":
    main()
