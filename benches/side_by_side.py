#!/usr/bin/env python3
"""Issue 13's floors, side by side: kinirl's benches against the references of ../shared/perfref.

Each round times, one thread each, in one process each:
  * PyTorch's fwd + bwd + Adam of the authors' network (`bench_net.py 1`) and kinirl's training
    step (`cargo bench --bench train_step -- ours/`), ratio ours / PyTorch (floor <= 0.5);
  * numpy's value iteration + policy + SVF + NLL (`bench_mdp.py numpy`) and kinirl's
    (`cargo bench --bench mdp -- synchronous/authors`), ratio numpy / ours (floor >= 25).
The reference runs first in odd rounds and second in even ones, so that a drift of the
machine's speed within a round favours neither side. The figures are the references' medians
and criterion's means. At the end: each side's median over the rounds, the ratio of those
medians, and in how many rounds each floor held.

Usage: python3 benches/side_by_side.py [--rounds 5] [--only step|mdp] [--out FILE.json]
(from the project root; the references' set-up is in ../shared/perfref/README.md).
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time

STEP_FLOOR = 0.5  # ours / PyTorch, at most
MDP_FLOOR = 25.0  # numpy / ours, at least
UNITS = {"s": 1.0, "ms": 1e-3, "µs": 1e-6, "us": 1e-6, "ns": 1e-9}


def cpu():
    """The CPU as /proc/cpuinfo gives its first processor, and the cores the process may use."""
    fields = {}
    with open("/proc/cpuinfo") as f:
        for line in f:
            if not line.strip():
                break
            key, _, value = line.partition(":")
            fields[key.strip()] = value.strip()
    return {
        "model_name": fields.get("model name"),
        "family": fields.get("cpu family"),
        "model": fields.get("model"),
        "mhz": fields.get("cpu MHz"),
        "avx512f": "avx512f" in fields.get("flags", "").split(),
        "cores": len(os.sched_getaffinity(0)),
    }


def bench_executables():
    """Builds the two criterion benches and returns their executables by target name."""
    out = subprocess.run(
        ["cargo", "bench", "--no-run", "--bench", "train_step", "--bench", "mdp", "--message-format=json"],
        check=True, capture_output=True, text=True).stdout
    exes = {}
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable"):
            exes[msg["target"]["name"]] = msg["executable"]
    return exes


def run(cmd, pattern, what):
    """Runs `cmd` and returns the first match of `pattern` in its output; exits naming `what`
    and the command's output if there is none."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    match = re.search(pattern, proc.stdout)
    if proc.returncode != 0 or not match:
        sys.exit(f"side_by_side: no {what} in the output of {' '.join(cmd)} (exit {proc.returncode}):\n"
                 f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return match


def criterion_mean(exe, name):
    """Criterion's mean time of the benches matching `name`, in seconds."""
    m = run([exe, "--bench", name], r"time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]", f"criterion time for {name}")
    return float(m.group(1)) * UNITS[m.group(2)]


def reference_median(python, script, args, label):
    """A perfref script's median on its `RESULT` line whose fields start with `label` (fields
    separated by `|`, spaces around them ignored), in seconds."""
    fields = r"\s*\|\s*".join(re.escape(f.strip()) for f in label.split("|"))
    m = run([python, script, *args], fields + r"\s*\|.*?median\s+([\d.]+) ms", f"'{label}' line")
    return float(m.group(1)) * 1e-3


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--only", choices=["step", "mdp"])
    ap.add_argument("--python", default=os.path.expanduser("~/.cache/kinirl-perfref/bin/python"))
    ap.add_argument("--perfref", default=os.path.join("..", "shared", "perfref"))
    ap.add_argument("--out", help="also write every figure here as JSON")
    args = ap.parse_args()
    for path in [args.python, os.path.join(args.perfref, "bench_net.py")]:
        if not os.path.exists(path):
            sys.exit(f"side_by_side: {path} is missing; set up the references as ../shared/perfref/README.md says")
    exes = bench_executables()
    net, mdp = (os.path.join(args.perfref, s) for s in ["bench_net.py", "bench_mdp.py"])
    pairs = {
        "step": (lambda: reference_median(args.python, net, ["1"], "fwd+bwd+Adam | B=16 | threads=1"),
                 lambda: criterion_mean(exes["train_step"], "ours/"),
                 lambda ref, ours: ours / ref, lambda r: r <= STEP_FLOOR),
        "mdp": (lambda: reference_median(args.python, mdp, ["numpy"], "VI+policy+SVF+NLL"),
                lambda: criterion_mean(exes["mdp"], "synchronous/authors"),
                lambda ref, ours: ref / ours, lambda r: r >= MDP_FLOOR),
    }
    kinds = [args.only] if args.only else list(pairs)
    info = cpu()
    print(f"CPU: {info['model_name']}, family {info['family']} model {info['model']}, {info['mhz']} MHz, "
          f"AVX-512 {'yes' if info['avx512f'] else 'no'}, {info['cores']} cores; one thread per bench", flush=True)
    rounds, start = [], time.time()
    for r in range(1, args.rounds + 1):
        row = {"round": r, "start": time.strftime("%H:%M:%S")}
        for kind in kinds:
            reference, ours, ratio, holds = pairs[kind]
            if r % 2:
                ref_t, ours_t = reference(), ours()
            else:
                ours_t, ref_t = ours(), reference()
            row[kind] = {"reference_s": ref_t, "ours_s": ours_t, "ratio": ratio(ref_t, ours_t),
                         "floor_held": holds(ratio(ref_t, ours_t))}
        rounds.append(row)
        eta = (time.time() - start) / r * (args.rounds - r)
        print(f"round {r}/{args.rounds} ({row['start']}): " + "; ".join(
            f"{k} {row[k]['reference_s'] * 1e3:.2f} / {row[k]['ours_s'] * 1e3:.3f} ms = {row[k]['ratio']:.3f}"
            f"{'' if row[k]['floor_held'] else ' (floor missed)'}" for k in kinds) + f"; ETA {eta:.0f} s", flush=True)
    summary = {}
    for kind in kinds:
        reference, ours, ratio, holds = pairs[kind]
        ref_med = statistics.median(x[kind]["reference_s"] for x in rounds)
        ours_med = statistics.median(x[kind]["ours_s"] for x in rounds)
        summary[kind] = {"reference_median_s": ref_med, "ours_median_s": ours_med,
                         "ratio_of_medians": ratio(ref_med, ours_med),
                         "median_ratio": statistics.median(x[kind]["ratio"] for x in rounds),
                         "rounds_floor_held": sum(x[kind]["floor_held"] for x in rounds)}
        s = summary[kind]
        print(f"{kind}: medians {ref_med * 1e3:.2f} / {ours_med * 1e3:.3f} ms, ratio of medians "
              f"{s['ratio_of_medians']:.3f}, median ratio {s['median_ratio']:.3f}, floor "
              f"({'<=' if kind == 'step' else '>='} {STEP_FLOOR if kind == 'step' else MDP_FLOOR}) held in "
              f"{s['rounds_floor_held']} of {len(rounds)} rounds")
    both = sum(all(x[k]["floor_held"] for k in kinds) for x in rounds)
    print(f"every floor held in {both} of {len(rounds)} rounds")
    if args.out:
        commit = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True).stdout.strip()
        record = {"cpu": info, "commit": commit, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                  "rounds": rounds, "summary": summary, "rounds_every_floor_held": both}
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(record, f, indent=1)
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
