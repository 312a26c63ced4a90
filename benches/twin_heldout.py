#!/usr/bin/env python3
"""The twin's held-out error, with and without the patient's calibration bursts.

Draws N vertical-arm patients unlike the training population (a fixed random stream, so a run
is reproducible): recruitment thresholds 1.5-5 uC with midpoints 2-5 uC above them, spread
0.6-1.5 uC, reach 0.18-0.40, strength 0.7-1.3, initial fatigue 0-0.45, fatigue rates
0.005-0.02 /s, recovery 0.001-0.003 /s. For each: `stimloop calibrate` (levels 1-20, 5 s
apart, until the gate stops one), a two-episode PID session of periodic targets through the
profile (`stimloop session --controller pid`), then `stimloop twin --hold-out` on the session's
first episode, without and with `--calibration`: the fit's RMSE, the held-out second episode's
RMSE for the twin and for the population-mean patient, and the fit's seconds.

    python3 benches/twin_heldout.py [--patients 8] [--episode-s 180] [--rest-s 60]
        [--profile profiles/demo.toml] [--stimloop target/release/stimloop]
"""

import argparse
import json
import random
import subprocess
import tempfile
from pathlib import Path

TRICEPS = """
[triceps]
initial_fatigue = 0.0
fatigue_rate = 0.01
strength = 1.0
[triceps.recruitment]
threshold_nc = 2000.0
half_nc = 5000.0
spread_nc = 1000.0
saturation = 0.25
"""


def patient(rng):
    threshold = rng.uniform(1500, 5000)
    return f"""[biceps]
initial_fatigue = {rng.uniform(0, 0.45):.3f}
fatigue_rate = {rng.uniform(0.005, 0.02):.4f}
recovery_rate = {rng.uniform(0.001, 0.003):.4f}
strength = {rng.uniform(0.7, 1.3):.3f}
[biceps.recruitment]
threshold_nc = {threshold:.0f}
half_nc = {threshold + rng.uniform(2000, 5000):.0f}
spread_nc = {rng.uniform(600, 1500):.0f}
saturation = {rng.uniform(0.18, 0.40):.3f}
""" + TRICEPS


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patients", type=int, default=8)
    ap.add_argument("--episode-s", type=float, default=180.0)
    ap.add_argument("--rest-s", type=float, default=60.0)
    ap.add_argument("--profile", default="profiles/demo.toml")
    ap.add_argument("--stimloop", default="target/release/stimloop")
    args = ap.parse_args()
    run = lambda *a: subprocess.run([args.stimloop, *a], capture_output=True, text=True)
    rng = random.Random(7)
    print("patient  held-out RMSE, deg: sessions only / with calibration / population mean"
          "   (fit RMSE; seconds)")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for k in range(args.patients):
            p, c, s, t = (d / f"p{k}.toml", d / f"c{k}.json", d / f"s{k}.mcap", d / "t.toml")
            p.write_text(patient(rng))
            done = run("calibrate", "--profile", args.profile, "--patient", str(p), "--out", str(c))
            if done.returncode != 0:
                raise SystemExit(done.stderr)
            # A session the gate stops is still recorded (and still fitted).
            run("session", "--profile", args.profile, "--simulate", "--controller", "pid",
                "--task", "periodic", "--episodes", "2", "--episode-s", str(args.episode_s),
                "--rest-s", str(args.rest_s), "--patient", str(p), "--record", str(s))
            cells = []
            population = None
            for extra in ([], ["--calibration", str(c)]):
                done = run("twin", "--recording", str(s), *extra, "--out", str(t), "--hold-out",
                           "--json")
                if done.returncode != 0:
                    cells.append("-")
                    continue
                j = json.loads(done.stdout)
                population = j["held_out"]["population_rmse_deg"]
                cells.append(f"{j['held_out']['twin_rmse_deg']:.2f} "
                             f"({j['fit_rmse_deg']:.2f}; {j['seconds']:.1f} s)")
            pop = f"{population:.2f}" if population is not None else "-"
            print(f"{k:>7}  {cells[0]:<22} {cells[1]:<22} {pop}", flush=True)


if __name__ == "__main__":
    main()
