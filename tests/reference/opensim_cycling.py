#!/usr/bin/env python3
"""Generate the OpenSim 4.6 figures StimLoop's FES-cycling simulator is built from and checked against.

The model is the closed FES-cycling model (Gait10dof18musc legs on a crank, pelvis fixed, ankles
locked, each foot held on its pedal axle: one degree of freedom, the crank).

What it writes:
  * src/model/data/cycling_length_breaks.csv  where a muscle's length jumps or kinks (a
      conditional path point joins or leaves its path): muscle, crank_rad, length and slope
      before and after.
  * src/model/data/cycling_geometry.csv  every 1 deg of crank angle (0..359): the crank-angle
      functions the simulator needs, each with its derivative by the crank angle (d_ columns):
      hip_flexion_r, knee_angle_r, hip_flexion_l, knee_angle_l (rad); inertia (kg m^2, the
      system's kinetic energy is inertia * crank_speed^2 / 2, the pedals keeping their
      orientation as they do when they spin freely); potential (J, gravity); and the
      musculotendon length of each of the 18 muscles (m).
  * tests/data/opensim_cycling/<name>.excitation.csv  t,rect_fem_r,glut_max_r,hamstrings_r,
      rect_fem_l,glut_max_l,hamstrings_l, zero-order hold, every other muscle at 0.01.
  * tests/data/opensim_cycling/<name>.csv  the forward simulation every 10 ms from t=0:
      t,crank_rad,crank_rad_s,hip_flexion_r,knee_angle_r,hip_flexion_l,knee_angle_l.
  * tests/data/opensim_cycling/runs.json  the runs with a one-line description each.
The two runs shipped with the model are reproduced first (the script stops if it cannot) and
copied in unchanged. Most generated runs choose the pattern from the crank angle OpenSim
simulates, every 0.1 s, as a controller would (the excitation file records what was chosen):
windows timed for an assumed cadence drift out of phase, the crank stalls and rocks, and whether
it then makes it over dead centre hangs on differences far below any simulator's accuracy. For
the same reason there is no run of the windows at 0.25: the crank rocks for 3 s before it
turns, and OpenSim itself at accuracy 1e-8 ends 4.4 rad away from its own run at 1e-6.

Conventions (those of the shipped runs): the model's default pose assembled, at rest, every
activation 0.01, muscles equilibrated (Model.equilibrateMuscles); excitations from a
PrescribedController with Constant functions, the integrator restarted where they change;
OpenSim's default Runge-Kutta-Merson integrator, accuracy 1e-6.

Run from the repository root (needs tests/reference/requirements.txt installed):
    ~/.cache/stimloop/tools-venv/bin/python tests/reference/opensim_cycling.py \
        [--model ../shared/reference/data/cycling/fes_cycling_closed.osim]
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

STIMULATED = ["rect_fem_r", "glut_max_r", "hamstrings_r", "rect_fem_l", "glut_max_l",
              "hamstrings_l"]
JOINTS = ["hip_flexion_r", "knee_angle_r", "hip_flexion_l", "knee_angle_l"]
CRANK = "gearToGround_coord_0"
PEDALS = ["rightPedalToGear_coord_0", "leftPedalToGear_coord_0"]
COLUMNS = ["t", "crank_rad", "crank_rad_s"] + JOINTS
DT_OUT = 0.01
ACCURACY = 1e-6
INITIAL_ACTIVATION = 0.01
FD_STEP = 1e-5           # rad, central differences of the assembled geometry
CHOOSE_S = 0.1           # a controller's period, s
START_CRANK_RAD = -0.0014294565919387775   # the default pose assembled

# de Sousa's windows of the right leg (crank deg, start -> end); the left leg is 180 deg later.
WINDOWS = {"rect_fem": (300.0, 40.0), "hamstrings": (70.0, 170.0), "glut_max": (30.0, 100.0)}
# De Sousa's crank angle in the model's: his pedalling direction is the model's negative crank
# direction, and his 0 deg lies at 40 deg of the model's crank (where each muscle's moment arm
# about the crank puts its window; the shipped runs' patterns turn the crank the other way).
DESOUSA_ZERO_DEG = 40.0


class Cycling:
    """The closed model with a PrescribedController holding one Constant excitation per muscle."""

    def __init__(self, model_path):
        self.model = osim.Model(model_path)
        ctrl = osim.PrescribedController()
        ctrl.setName("excitations")
        muscles = self.model.getMuscles()
        self.names = [muscles.get(i).getName() for i in range(muscles.getSize())]
        for name in self.names:
            ctrl.addActuator(muscles.get(name))
            ctrl.prescribeControlForActuator(name, osim.Constant(INITIAL_ACTIVATION))
        self.model.addController(ctrl)
        for name in self.names:
            self.muscle(name).set_default_activation(INITIAL_ACTIVATION)
        self.state = self.model.initSystem()
        self.ctrl = osim.PrescribedController.safeDownCast(
            self.model.getControllerSet().get("excitations"))
        cs = self.model.getCoordinateSet()
        self.crank = cs.get(CRANK)
        self.joints = [cs.get(n) for n in JOINTS]
        self.pedals = [cs.get(n) for n in PEDALS]
        self.muscles = [self.muscle(n) for n in self.names]
        bodies = self.model.getBodySet()
        self.bodies = [bodies.get(i) for i in range(bodies.getSize())]
        self.feet = [(bodies.get(side + "_Foot_Support"), bodies.get(side + "_Pedal"))
                     for side in ("Right", "Left")]

    def muscle(self, name):
        return osim.Millard2012EquilibriumMuscle.safeDownCast(self.model.getMuscles().get(name))

    def set_excitations(self, stimulated):
        """Six stimulated excitations (STIMULATED order); the others stay at the minimum."""
        funcs = self.ctrl.get_ControlFunctions()
        by_name = dict(zip(STIMULATED, stimulated))
        for i, name in enumerate(self.names):
            osim.Constant.safeDownCast(funcs.get(i)).setValue(
                float(by_name.get(name, INITIAL_ACTIVATION)))

    # -- geometry ------------------------------------------------------------------------------

    def foot_gap(self, s, leg):
        self.model.realizePosition(s)
        foot, pedal = self.feet[leg]
        f, p = foot.getPositionInGround(s), pedal.getPositionInGround(s)
        return np.array([f.get(0) - p.get(0), f.get(1) - p.get(1)])

    def close_loop(self, s, theta):
        """Puts the crank at theta and solves each leg's hip and knee so its foot is on its
        pedal axle (Newton from the current pose, so the knee stays on its branch)."""
        self.crank.setValue(s, theta, False)
        for leg in range(2):
            hip, knee = self.joints[2 * leg], self.joints[2 * leg + 1]
            for _ in range(50):
                gap = self.foot_gap(s, leg)
                if np.abs(gap).max() < 1e-14:
                    break
                jac = np.zeros((2, 2))
                for j, c in enumerate((hip, knee)):
                    v = c.getValue(s)
                    c.setValue(s, v + 1e-7, False)
                    jac[:, j] = (self.foot_gap(s, leg) - gap) / 1e-7
                    c.setValue(s, v, False)
                d = np.linalg.solve(jac, -gap)
                hip.setValue(s, hip.getValue(s) + d[0], False)
                knee.setValue(s, knee.getValue(s) + d[1], False)
            else:
                raise RuntimeError("leg %d does not reach its pedal at %.4f rad" % (leg, theta))
        self.model.realizePosition(s)

    def positions(self, s, theta):
        """Joint angles, gravity potential and muscle lengths with the crank at theta."""
        self.close_loop(s, theta)
        g = self.model.getGravity()
        potential = 0.0
        for b in self.bodies:
            r = b.findStationLocationInGround(s, b.getMassCenter())
            potential -= b.getMass() * sum(g.get(i) * r.get(i) for i in range(3))
        return (np.array([c.getValue(s) for c in self.joints]), potential,
                np.array([mu.getLength(s) for mu in self.muscles]))

    def conditional_points(self):
        """(muscle index, coordinate index in JOINTS, range ends) of every conditional path
        point on a leg joint: where the coordinate crosses an end, the point joins or leaves the
        path and the muscle's length has a kink."""
        points = []
        for i, mu in enumerate(self.muscles):
            path = mu.getGeometryPath().getPathPointSet()
            for k in range(path.getSize()):
                cond = osim.ConditionalPathPoint.safeDownCast(path.get(k))
                if cond is None:
                    continue
                name = cond.getCoordinate().getName()
                if name in JOINTS:
                    points.append((i, JOINTS.index(name),
                                   (cond.get_range(0), cond.get_range(1))))
        return points

    def path_size(self, s, theta, muscle):
        self.close_loop(s, theta)
        return self.muscles[muscle].getGeometryPath().getCurrentPath(s).getSize()

    def breaks(self):
        """Where a muscle's length jumps or kinks over a turn: (muscle, crank rad, length before,
        length after, slope before, slope after). A conditional path point joins or leaves the
        path where its coordinate crosses a range end; the crank angle where the muscle's path
        changes is found by bisection."""
        s = osim.State(self.state)
        joints = [self.positions(s, math.radians(d))[0] for d in range(361)]
        out = []
        for muscle, joint, ends in self.conditional_points():
            for end in ends:
                for d in range(360):
                    a, b = joints[d][joint] - end, joints[d + 1][joint] - end
                    if a * b > 0 or a == b:
                        continue
                    # A little either side: the point switches near, not exactly at, the end.
                    lo, hi = math.radians(d - 0.5), math.radians(d + 1.5)
                    size = self.path_size(s, lo, muscle)
                    if self.path_size(s, hi, muscle) == size:
                        continue
                    for _ in range(30):
                        mid = 0.5 * (lo + hi)
                        if self.path_size(s, mid, muscle) == size:
                            lo = mid
                        else:
                            hi = mid
                    # Either side by more than the bisection's width (and the legs' solver's
                    # tolerance), so each side's pose is solved afresh.
                    root, side, h = 0.5 * (lo + hi), 1e-8, 1e-6
                    length = lambda theta: self.positions(s, theta)[2][muscle]
                    before, after = length(root - side), length(root + side)
                    out.append((self.names[muscle], root, before, after,
                                (before - length(root - side - h)) / h,
                                (length(root + side + h) - after) / h))
        return sorted(out, key=lambda b: (b[0], b[1]))

    def geometry(self):
        s = osim.State(self.state)
        rows = []
        for deg in range(360):
            theta = math.radians(deg)
            plus = self.positions(s, theta + FD_STEP)
            minus = self.positions(s, theta - FD_STEP)
            q, potential, lengths = self.positions(s, theta)
            dq = (plus[0] - minus[0]) / (2 * FD_STEP)
            dpot = (plus[1] - minus[1]) / (2 * FD_STEP)
            dlen = (plus[2] - minus[2]) / (2 * FD_STEP)
            # Kinetic energy at unit crank speed: joints at dq/dtheta, the free pedals keeping
            # their orientation in space (nothing turns them about their axles).
            self.crank.setSpeedValue(s, 1.0)
            for c, v in zip(self.joints, dq):
                c.setSpeedValue(s, v)
            for p in self.pedals:
                p.setSpeedValue(s, -1.0)
            self.model.realizeVelocity(s)
            inertia = 2.0 * self.model.calcKineticEnergy(s)
            rows.append((deg, q, dq, inertia, potential, dpot, lengths, dlen))
        # The inertia's derivative: spectral, since it is smooth and periodic on the grid.
        return rows

    # -- forward simulation --------------------------------------------------------------------

    def initial_state(self, exc0):
        s = osim.State(self.state)
        s.setTime(0.0)
        self.set_excitations(exc0)
        for c in self.model.getCoordinateSet():
            c.setSpeedValue(s, 0.0)
        for mu in self.muscles:
            mu.setActivation(s, INITIAL_ACTIVATION)
        self.model.equilibrateMuscles(s)
        return s

    def row(self, s):
        self.model.realizeVelocity(s)
        return ([s.getTime(), self.crank.getValue(s), self.crank.getSpeedValue(s)]
                + [c.getValue(s) for c in self.joints])

    def controls(self, s):
        self.model.realizeVelocity(s)
        c = self.model.getControls(s)
        return [c.get(i) for i in range(c.size())]


def simulate(model_path, duration, schedule=None, choose=None):
    """Rows of COLUMNS every DT_OUT from t=0, and the schedule they ran. The excitations come
    from `schedule` (rows of (t, six excitations)) or, every CHOOSE_S, from
    `choose(t, crank_rad, crank_rad_s)` (a controller acting on the crank it measures)."""
    model = Cycling(model_path)
    if choose is not None:
        schedule = [(0.0, choose(0.0, START_CRANK_RAD, 0.0))]
    s = model.initial_state(schedule[0][1])
    n_out = int(round(duration / DT_OUT))
    every = int(round(CHOOSE_S / DT_OUT))
    changes = {int(round(t / DT_OUT)): exc for t, exc in schedule[1:]}
    rows = [model.row(s)]
    mgr = None
    for k in range(1, n_out + 1):
        if choose is not None and k > 1 and (k - 1) % every == 0:
            t, crank, speed = rows[-1][:3]
            exc = choose(t, crank, speed)
            if exc != schedule[-1][1]:
                schedule.append((round(t, 6), exc))
                changes[k - 1] = exc
        if mgr is None or (k - 1) in changes:
            s = osim.State(s)
            if (k - 1) in changes:
                model.set_excitations(changes[k - 1])
            mgr = osim.Manager(model.model)
            mgr.setIntegratorAccuracy(ACCURACY)
            mgr.initialize(s)
            expected = dict(zip(STIMULATED, schedule[0][1] if k == 1 else changes[k - 1]))
            got = dict(zip(model.names, model.controls(s)))
            if max(abs(got[n] - v) for n, v in expected.items()) > 1e-12:
                raise RuntimeError("controller did not take the new excitations")
        s = mgr.integrate(k * DT_OUT)
        rows.append(model.row(s))
    return np.array(rows), schedule


# ----------------------------------------------------------------------------------------------
# Excitation schedules.

def in_window(deg, window):
    start, end = window
    deg %= 360.0
    return start <= deg < end if start < end else (deg >= start or deg < end)


def pattern(duration, cadence_rpm, amplitude, phase_deg=0.0, step=0.1):
    """de Sousa's pattern for a crank turning at an assumed steady cadence from 0 deg:
    each muscle at `amplitude` (a float or a dict by muscle) inside its window (shifted by
    `phase_deg`), 0.01 outside; rows every `step` s (zero-order hold), repeats dropped."""
    rows = []
    for i in range(int(round(duration / step))):
        t = i * step
        crank = math.degrees(2 * math.pi * cadence_rpm / 60.0 * t)
        exc = []
        for name in STIMULATED:
            base, side = name.rsplit("_", 1)
            deg = crank - phase_deg + (180.0 if side == "l" else 0.0)
            amp = amplitude[base] if isinstance(amplitude, dict) else amplitude
            exc.append(round(amp, 4) if in_window(deg, WINDOWS[base]) else INITIAL_ACTIVATION)
        if not rows or rows[-1][1] != exc:
            rows.append((round(t, 6), exc))
    return rows


def by_crank(amplitude, phase_deg=0.0, lead_s=0.05):
    """A controller for `simulate`: de Sousa's pattern by the measured crank angle, looking
    `lead_s` ahead at the measured speed (muscles take time to pull); `amplitude(t)` gives a float
    or a dict by muscle."""
    def choose(t, crank, speed):
        deg = DESOUSA_ZERO_DEG - math.degrees(crank + speed * lead_s) - phase_deg
        amp = amplitude(t)
        exc = []
        for name in STIMULATED:
            base, side = name.rsplit("_", 1)
            a = amp[base] if isinstance(amp, dict) else amp
            exc.append(round(a, 4) if in_window(deg + (180.0 if side == "l" else 0.0),
                                                 WINDOWS[base]) else INITIAL_ACTIVATION)
        return exc
    return choose


def by_cadence(target_rpm, shares=None):
    """A controller for `simulate`: de Sousa's pattern by the crank angle, at an amplitude from
    a proportional controller on the cadence (rpm, his direction), times each muscle's share
    (a dict by muscle; all 1 by default)."""
    def choose(t, crank, speed):
        cadence = -speed * 60.0 / (2 * math.pi)
        amplitude = min(0.8, max(0.01, 0.15 + 0.03 * (target_rpm(t) - cadence)))
        amp = ({m: max(0.01, amplitude * k) for m, k in shares.items()} if shares
               else amplitude)
        return by_crank(lambda _: amp)(t, crank, speed)
    return choose


def build_runs():
    """name -> dict(duration, description, and a schedule or a controller)."""
    runs = {}

    def add(name, description, schedule=None, choose=None, duration=10.0):
        runs[name] = dict(duration=duration, schedule=schedule, choose=choose,
                          description=description)

    add("crank_pattern_a0.5", "de Sousa windows by the measured crank angle (0.05 s lead), "
        "all six at 0.5", choose=by_crank(lambda t: 0.5))
    add("crank_pattern_ramp", "windows by the crank angle, all six ramping 0.1 -> 0.6 over 10 s",
        choose=by_crank(lambda t: 0.1 + 0.05 * t))
    add("crank_pattern_late", "windows by the crank angle 20 deg late, no lead, all six at 0.4",
        choose=by_crank(lambda t: 0.4, phase_deg=20.0, lead_s=0.0))
    add("cadence_30rpm", "windows by the crank angle, amplitude from a proportional cadence "
        "controller holding 30 rpm (de Sousa's direction)", choose=by_cadence(lambda t: 30.0))
    add("cadence_35rpm_mixed", "as cadence_30rpm at 35 rpm, the glutei at 0.4 and the "
        "hamstrings at 0.7 of the quadriceps' amplitude", choose=by_cadence(
            lambda t: 35.0, {"rect_fem": 1.0, "glut_max": 0.4, "hamstrings": 0.7}))
    add("cadence_steps", "as cadence_30rpm, target 20 -> 45 -> 30 rpm every 10/3 s",
        choose=by_cadence(lambda t: 20.0 if t < 10 / 3 else 45.0 if t < 20 / 3 else 30.0))
    add("timed_45rpm_a0.8", "windows timed for a steady 45 rpm from 0 deg (open loop), all six "
        "at 0.8", schedule=pattern(10.0, 45.0, 0.8))
    rng = np.random.default_rng(13)
    rows = []
    for i in range(100):
        exc = [round(float(rng.uniform(0.01, 0.8)), 3) if rng.uniform() < 0.4
               else INITIAL_ACTIVATION for _ in STIMULATED]
        rows.append((round(0.1 * i, 6), exc))
    add("random_0.1s", "random excitations every 0.1 s: each muscle 0.01..0.8 with "
        "probability 0.4", schedule=rows)
    return runs


# ----------------------------------------------------------------------------------------------
# Output.

def fmt(v, digits):
    return "%.*f" % (digits, round(float(v), digits) + 0.0)


def write_run(path, data):
    with open(path, "w", newline="\n") as f:
        f.write(",".join(COLUMNS) + "\n")
        for r in data:
            f.write(fmt(r[0], 2) + "," + ",".join(fmt(v, 6) for v in r[1:]) + "\n")


def write_excitation(path, schedule):
    with open(path, "w", newline="\n") as f:
        f.write("t," + ",".join(STIMULATED) + "\n")
        for t, exc in schedule:
            f.write(fmt(t, 3) + "," + ",".join("%.4f" % e for e in exc) + "\n")


def read_excitation(path):
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return [(float(r[0]), [float(v) for v in r[1:]]) for r in data]


def periodic_derivative(values):
    """Derivative by the crank angle (rad) of a smooth function sampled every degree of a turn:
    spectral, exact for a smooth periodic function."""
    k = np.fft.rfftfreq(len(values), d=1.0 / len(values))
    return np.fft.irfft(1j * k * np.fft.rfft(values), n=len(values))


def write_geometry(path, names, rows):
    header = ["crank_deg"]
    for j in JOINTS:
        header += [j, "d_" + j]
    header += ["inertia", "d_inertia", "potential", "d_potential"]
    for n in names:
        header += [n, "d_" + n]
    dinertia = periodic_derivative(np.array([r[3] for r in rows]))
    with open(path, "w", newline="\n") as f:
        f.write(",".join(header) + "\n")
        for (deg, q, dq, inertia, pot, dpot, lengths, dlen), dinert in zip(rows, dinertia):
            cells = [str(deg)]
            for v, d in zip(q, dq):
                cells += [fmt(v, 9), fmt(d, 9)]
            cells += [fmt(inertia, 9), fmt(dinert, 9), fmt(pot, 9), fmt(dpot, 9)]
            for v, d in zip(lengths, dlen):
                cells += [fmt(v, 9), fmt(d, 9)]
            f.write(",".join(cells) + "\n")


def write_breaks(path, breaks):
    with open(path, "w", newline="\n") as f:
        f.write("muscle,crank_rad,length_before,length_after,slope_before,slope_after\n")
        for name, root, *figures in breaks:
            f.write("%s,%s,%s\n" % (name, fmt(root % (2 * math.pi), 12),
                                    ",".join(fmt(v, 9) for v in figures)))


def main(argv=None):
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(
        repo, "..", "shared", "reference", "data", "cycling", "fes_cycling_closed.osim"))
    ap.add_argument("--out", default=os.path.join(repo, "tests", "data", "opensim_cycling"))
    ap.add_argument("--geometry", default=os.path.join(repo, "src", "model", "data"),
                    help="where cycling_geometry.csv and cycling_length_breaks.csv go")
    ap.add_argument("--only", nargs="*", help="simulate only these runs (debugging)")
    args = ap.parse_args(argv)
    osim.Logger.setLevelString("error")
    model_path = os.path.abspath(args.model)
    ref_dir = os.path.dirname(model_path)
    os.makedirs(args.out, exist_ok=True)

    model = Cycling(model_path)
    rows = model.geometry()
    write_geometry(os.path.join(args.geometry, "cycling_geometry.csv"), model.names, rows)
    breaks = model.breaks()
    write_breaks(os.path.join(args.geometry, "cycling_length_breaks.csv"), breaks)
    print("length breaks: %s" % ", ".join("%s at %.2f deg (%+.1e m)" % (
        b[0], math.degrees(b[1]), b[3] - b[2]) for b in breaks))
    print("geometry: inertia %.4f..%.4f kg m^2" % (min(r[3] for r in rows),
                                                  max(r[3] for r in rows)))

    index = []
    for n in (1, 2):
        name = "opensim_shared_%d" % n
        schedule = read_excitation(os.path.join(ref_dir, "excitation_shared_%d.csv" % n))
        ref = np.loadtxt(os.path.join(ref_dir, name + ".csv"), delimiter=",", skiprows=1)
        duration = round(ref[-1, 0], 6)
        if args.only is None or name in args.only:
            sim, _ = simulate(model_path, duration, schedule)
            err = np.abs(sim - ref).max(axis=0)
            print("%-24s reproduced: max |d crank| %.2e rad, |d speed| %.2e rad/s"
                  % (name, err[1], err[2]))
            if err[1] > 1e-3:
                sys.exit("%s not reproduced" % name)
        shutil.copyfile(os.path.join(ref_dir, name + ".csv"), os.path.join(args.out, name + ".csv"))
        write_excitation(os.path.join(args.out, name + ".excitation.csv"), schedule)
        index.append(dict(name=name, duration_s=duration,
                          description="OpenSim reference run shipped with the model (copied)"))

    for name, run in build_runs().items():
        index.append(dict(name=name, duration_s=run["duration"], description=run["description"]))
        if args.only is not None and name not in args.only:
            continue
        data, schedule = simulate(model_path, run["duration"], run["schedule"], run["choose"])
        write_run(os.path.join(args.out, name + ".csv"), data)
        write_excitation(os.path.join(args.out, name + ".excitation.csv"), schedule)
        rpm = data[:, 2] * 60 / (2 * math.pi)
        print("%-24s crank %.2f rad after %.0f s, cadence %.1f..%.1f rpm"
              % (name, data[-1, 1], run["duration"], rpm.min(), rpm.max()))

    with open(os.path.join(args.out, "runs.json"), "w", newline="\n") as f:
        json.dump(index, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main()
