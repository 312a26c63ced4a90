#!/usr/bin/env python3
"""Cycling: the learning controller against the PID with de Sousa's pattern, paired.

Every (policy, task, patient) runs `stimloop eval --plant cycling --controller rl --compare
pid`, so both controllers meet the same cyclist and cadence trajectory from the same start.
Prints, per policy and task, the mean RMSE (rpm) of each controller, the ratio of the means,
the second half's, the stimulation change per step and the mean stimulation (rl / pid), and on
how many patients the policy won; then the same over every policy.

    python3 benches/cycling_eval.py --policies DIR... [--seeds 100..109] [--tasks T...]
        [--patients FILE.toml...] [--profile FILE.toml] [--stimloop target/release/stimloop]

`--patients` adds cyclists from files (outside the training population) to the sampled ones.
`--profile` stimulates both controllers through a cycling profile's levels and limits, as a
session does (the PID with the profile's gains).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile


def seeds(text):
    lo, hi = text.split("..")
    return list(range(int(lo), int(hi) + 1))


def run(stimloop, policy, task, patient, out, profile=None):
    args = [stimloop, "eval", "--plant", "cycling", "--controller", "rl", "--policy", policy,
            "--compare", "pid", "--task", task, "--json", out]
    args += ["--profile", profile] if profile else []
    args += ["--patient", patient] if patient.endswith(".toml") else ["--seed", patient]
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    with open(out) as f:
        report = json.load(f)
    return {k: (report[k]["rmse_rpm"], report[k]["rmse_second_half_rpm"],
                report[k]["mean_stimulation_change"], report[k]["mean_stimulation"])
            for k in ("rl", "pid")}


def summary(label, rows):
    mean = lambda xs: sum(xs) / len(xs)
    rl = [r["rl"][0] for r in rows]
    pid = [r["pid"][0] for r in rows]
    rl2 = [r["rl"][1] for r in rows]
    pid2 = [r["pid"][1] for r in rows]
    won = sum(a < b for a, b in zip(rl, pid))
    print(f"{label:34} rl {mean(rl):6.3f}  pid {mean(pid):6.3f}  ratio {mean(rl) / mean(pid):5.3f}"
          f"  2nd half {mean(rl2):6.3f} / {mean(pid2):6.3f} = {mean(rl2) / mean(pid2):5.3f}"
          f"  change/step {mean([r['rl'][2] for r in rows]):.3f} / "
          f"{mean([r['pid'][2] for r in rows]):.3f}  stimulation {mean([r['rl'][3] for r in rows]):.3f} / "
          f"{mean([r['pid'][3] for r in rows]):.3f}  rl better on {won}/{len(rows)}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--policies", nargs="+", required=True)
    p.add_argument("--seeds", type=seeds, default=seeds("100..109"))
    p.add_argument("--tasks", nargs="+", default=["cadence-steps", "cadence-ramps", "mixed"])
    p.add_argument("--patients", nargs="*", default=[])
    p.add_argument("--profile", default=None)
    p.add_argument("--stimloop", default="target/release/stimloop")
    a = p.parse_args()
    patients = [str(s) for s in a.seeds] + a.patients
    every = []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "m.json")
        for policy in a.policies:
            for task in a.tasks:
                rows = [run(a.stimloop, policy, task, patient, out, a.profile)
                        for patient in patients]
                summary(f"{os.path.basename(policy.rstrip('/'))} {task}", rows)
                every += rows
                sys.stdout.flush()
    summary("all", every)


if __name__ == "__main__":
    main()
