#!/usr/bin/python3
"""Our `posereg fit --solver=adam` against the PyTorch reference
(tools/torch_head_trainer.py) on the same caches, head and schedule, over
several seeds, in one invocation (so the speed ratio is measured under the
same machine load). For every seed, ours then PyTorch's, one after the
other (never concurrently).

    /usr/bin/python3 tools/compare_with_torch.py --posereg=BUILD/posereg \
        --cache=train.h5 --val_cache=val.h5 --hidden=4096,500 \
        --seeds=1,2,3 --out=DIR [--stage1_epochs=10 --stage2_epochs=10]

Writes DIR/torch_comparison.json and .md and prints the Markdown table.
Reported:
  MedErr      mean over categories of the validation MedErr of each run;
              over the seeds: mean and standard deviation, and the
              difference of the means (ours - PyTorch). The random streams
              differ, so seed k of ours and seed k of PyTorch are not paired
              runs: the difference of the means is the comparison, the seed
              spread its noise.
  time        training seconds (per head: initialisation, epochs, precise BN;
              no cache loading, no validation) summed over heads, from our
              fit log and from the trainer's JSON; and each process's wall
              time. Speed ratio = PyTorch seconds / our seconds (> 1: ours is
              faster). Our time includes the per-epoch checkpoint `fit`
              always writes (head + Adam state), PyTorch's has none.
  load        /proc/loadavg before and after every run (other jobs share the
              CPU).
  parity      with --parity_cache=SMALL.h5 (N rows of one category, say 300)
              also a step-by-step check: our initial head (`fit
              --stage1_epochs=0 --stage2_epochs=0`, mean initialisation
              included) is loaded into PyTorch and both train on the rows in
              cache order (fit --shuffle=false, the trainer's --no_shuffle)
              in batches of --batch_size, the last one partial when N is not
              a multiple, so the two runs follow the same trajectory up to
              float rounding; reported: the largest relative difference of
              the per-epoch training cost and the final MedErr difference.
  selection   --selection=last (default): ours keeps its last iterate
              (--select_best=false --patience=0), as PyTorch does; fit's
              default would pick the best of its validations on the very
              set both are scored on.
  PyTorch runs with TUNED_ENV by default (--torch_env=tuned), its fastest
  setting on this machine, so the ratio is not inflated by its stock
  allocator and spinning OpenMP threads; --torch_env=stock runs it as is.
"""

import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# PyTorch's best setting on this machine (bench/README.md): glibc keeps the
# per-step buffers instead of mmapping and zero-filling them every step, and
# idle OpenMP threads sleep instead of spinning on a shared CPU.
TUNED_ENV = {"MALLOC_MMAP_THRESHOLD_": "33554432", "MALLOC_TRIM_THRESHOLD_": "17179869184",
             "OMP_WAIT_POLICY": "PASSIVE"}


def load_average():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def run(cmd, log_path, env=None):
    start = time.perf_counter()
    with open(log_path, "w") as log:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, text=True, env=env)
    seconds = time.perf_counter() - start
    with open(log_path, "a") as log:
        log.write(proc.stdout)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited with {proc.returncode} (see {log_path})")
    return proc.stdout, seconds


def run_ours(args, seed, out_dir, log_every=1000):
    os.makedirs(out_dir, exist_ok=True)
    heads = os.path.join(out_dir, "heads.h5")
    log_csv = os.path.join(out_dir, "log.csv")
    for path in (heads, log_csv):
        if os.path.exists(path):
            os.remove(path)
    ckpt = os.path.join(out_dir, "ckpt")
    subprocess.run(["rm", "-rf", ckpt], check=True)
    cmd = [args.posereg, "fit", "--solver=adam", f"--cache={args.cache}",
           f"--val_cache={args.val_cache}", f"--hidden={args.hidden}",
           f"--representation={args.representation}", f"--seed={seed}",
           f"--stage1_epochs={args.stage1_epochs}", f"--stage2_epochs={args.stage2_epochs}",
           f"--batch_size={args.batch_size}", f"--learning_rate={args.learning_rate}",
           f"--out={heads}", f"--log_csv={log_csv}", f"--checkpoint_dir={ckpt}",
           # Validation only at the start and end of each stage: it is
           # excluded from the logged time but not from the process's.
           f"--log_every={log_every}"]
    if args.selection == "last":
        # The PyTorch reference keeps its last iterate: so must ours (fit's
        # default keeps the best validated one, selected on --val_cache,
        # the very set both are scored on).
        cmd += ["--select_best=false", "--patience=0"]
    cmd += args.ours_args.split()
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(args.threads)
    load_before = load_average()
    stdout, wall = run(cmd, os.path.join(out_dir, "fit.log"), env)
    load_after = load_average()
    classes = {}
    for m in re.finditer(r"^\| (\S+) \| (\d+) \| (\d+) \| ([0-9.]+) \| ([0-9.]+) \| ([0-9.]+) \|",
                         stdout, re.M):
        classes[m.group(1)] = {"class": m.group(1), "num_train": int(m.group(2)),
                               "num_val": int(m.group(3)), "mederr_deg": float(m.group(4)),
                               "acc_pi6": float(m.group(5))}
    if not classes:
        sys.exit(f"could not parse the fit table in {out_dir}/fit.log")
    last = {}
    with open(log_csv) as f:
        for row in csv.DictReader(f):
            last[row["class"]] = float(row["wall_seconds"])
    for name, c in classes.items():
        c["train_seconds"] = last[name]
    return {"impl": "posereg", "seed": seed, "classes": list(classes.values()),
            "mean_mederr_deg": statistics.mean(c["mederr_deg"] for c in classes.values()),
            "train_seconds": sum(last.values()), "wall_seconds": wall,
            "load_before": load_before, "load_after": load_after}


def torch_command(args, seed):
    return [sys.executable, os.path.join(ROOT, "tools", "torch_head_trainer.py"),
            f"--cache={args.cache}", f"--val_cache={args.val_cache}",
            f"--hidden={args.hidden}", f"--representation={args.representation}",
            f"--seed={seed}", f"--stage1_epochs={args.stage1_epochs}",
            f"--stage2_epochs={args.stage2_epochs}", f"--batch_size={args.batch_size}",
            f"--learning_rate={args.learning_rate}", f"--threads={args.threads}"] + \
        args.torch_args.split()


def run_torch(args, seed, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    cmd = torch_command(args, seed)
    env = dict(os.environ)
    if args.torch_env == "tuned":
        env.update(TUNED_ENV)
    load_before = load_average()
    stdout, wall = run(cmd, os.path.join(out_dir, "torch_seed%d.log" % seed), env)
    load_after = load_average()
    result = json.loads(stdout.strip().splitlines()[-1])
    result.update({"wall_seconds": wall, "load_before": load_before, "load_after": load_after})
    return result


def run_parity(args, out_dir):
    """Same initial head, full-batch Adam: per-epoch costs side by side."""
    os.makedirs(out_dir, exist_ok=True)
    init = os.path.join(out_dir, "init_heads.h5")
    subprocess.run(["rm", "-rf", init, init + ".ckpt", init + ".log.csv"], check=True)
    seed = int(args.seeds.split(",")[0])
    common = [f"--hidden={args.hidden}", f"--representation={args.representation}",
              f"--seed={seed}"]
    # With the validation cache (or fit holds out 10% of the rows, and the
    # mean-rotation bias of the head PyTorch starts from would be another
    # one than ours starts from in the run below).
    run([args.posereg, "fit", "--solver=adam", f"--cache={args.parity_cache}",
         f"--val_cache={args.parity_cache}", "--holdout_fraction=0",
         "--stage1_epochs=0", "--stage2_epochs=0", f"--out={init}"] + common,
        os.path.join(out_dir, "init.log"))
    import h5py  # only needed here
    with h5py.File(args.parity_cache, "r") as f:
        n = int(f["features"].shape[0])
    parity_args = argparse.Namespace(**vars(args))
    parity_args.cache = args.parity_cache
    # Validation on the same rows: fit requires the same classes in both, and
    # the check compares trajectories, not generalisation.
    parity_args.val_cache = args.parity_cache
    # Mini-batches of --batch_size in cache order on both sides (no
    # shuffle), the last one partial unless N is a multiple: every step,
    # the stage switch and the per-stage schedule are compared, not only
    # full-batch steps.
    parity_args.selection = "last"
    parity_args.ours_args = args.ours_args + " --shuffle=false"
    parity_args.torch_args = args.torch_args + " --no_shuffle"
    ours = run_ours(parity_args, seed, os.path.join(out_dir, "ours"), log_every=1)
    cmd = torch_command(parity_args, seed) + [f"--init_heads={init}", "--log_epochs"]
    env = dict(os.environ)
    if args.torch_env == "tuned":
        env.update(TUNED_ENV)
    stdout, _ = run(cmd, os.path.join(out_dir, "torch.log"), env)
    theirs = json.loads(stdout.strip().splitlines()[-1])
    ours_rows = [r for r in csv.DictReader(open(os.path.join(out_dir, "ours", "log.csv")))
                 if r["stage"] != "init"]
    curve = theirs["classes"][0]["curve"]
    epochs = []
    for a, b in zip(ours_rows, curve):
        epochs.append({"epoch": int(a["iteration"]), "stage": a["stage"],
                       "ours_cost": float(a["train_cost"]), "torch_cost": b["train_cost"],
                       "ours_val_mederr": float(a["val_mederr_deg"]),
                       "torch_val_mederr": b["val_mederr_deg"]})
    worst = max(abs(e["ours_cost"] - e["torch_cost"]) / abs(e["torch_cost"]) for e in epochs)
    return {"cache": args.parity_cache, "n": n, "batch_size": args.batch_size, "seed": seed,
            "epochs": epochs,
            "max_relative_cost_difference": worst,
            "ours_mederr_deg": ours["mean_mederr_deg"],
            "torch_mederr_deg": theirs["mean_mederr_deg"]}


def one(load):
    """The 1-minute figure of a /proc/loadavg triple."""
    return load.split()[0]


def stats(values):
    return (statistics.mean(values), statistics.stdev(values) if len(values) > 1 else 0.0)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--posereg", default=os.path.join(ROOT, "build", "posereg"))
    p.add_argument("--cache", required=True)
    p.add_argument("--val_cache", required=True)
    p.add_argument("--hidden", default="4096,500")
    p.add_argument("--representation", default="axis_angle")
    p.add_argument("--seeds", default="1,2,3")
    p.add_argument("--stage1_epochs", type=int, default=10)
    p.add_argument("--stage2_epochs", type=int, default=10)
    p.add_argument("--batch_size", type=int, default=64)
    p.add_argument("--learning_rate", type=float, default=1e-3)
    p.add_argument("--threads", type=int, default=os.cpu_count(),
                   help="threads of both: PyTorch's set_num_threads, our OMP_NUM_THREADS")
    p.add_argument("--selection", default="last", choices=["last", "best"],
                   help="last: ours keeps the last iterate as PyTorch does (--select_best=false "
                        "--patience=0); best: fit's default selection on --val_cache (not a "
                        "fair comparison)")
    p.add_argument("--ours_args", default="", help="extra flags for posereg fit")
    p.add_argument("--torch_args", default="", help="extra flags for torch_head_trainer.py")
    p.add_argument("--torch_from", default="",
                   help="take PyTorch's runs from this earlier torch_comparison.json (same "
                        "caches, recipe and seeds) instead of running them again")
    p.add_argument("--torch_env", default="tuned", choices=["tuned", "stock"],
                   help="tuned: PyTorch with TUNED_ENV (its best setting here); stock: as is")
    p.add_argument("--parity_cache", default="",
                   help="also run the step-by-step parity check on this (small, one-category) "
                        "cache")
    p.add_argument("--skip_seeds", action="store_true",
                   help="only the parity check")
    p.add_argument("--commit", default="",
                   help="commit --posereg was built from (default: this checkout's HEAD)")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    os.makedirs(args.out, exist_ok=True)
    commit = args.commit or subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"],
                                           stdout=subprocess.PIPE, text=True).stdout.strip()
    parity = run_parity(args, os.path.join(args.out, "parity")) if args.parity_cache else None
    if parity:
        print(f"parity ({parity['n']} samples, batches of {parity['batch_size']} in cache order, "
              f"same initial head): "
              f"largest relative difference of the per-epoch training cost "
              f"{parity['max_relative_cost_difference']:.2e}; final MedErr ours "
              f"{parity['ours_mederr_deg']:.3f}, PyTorch {parity['torch_mederr_deg']:.3f} deg",
              flush=True)
    if args.skip_seeds:
        with open(os.path.join(args.out, "parity.json"), "w") as f:
            json.dump(parity, f, indent=1)
        return
    previous = None
    if args.torch_from:
        # PyTorch's runs of an earlier comparison at the same recipe (its
        # seeds are deterministic: torch threads and streams fixed), when only
        # our side changed.
        with open(args.torch_from) as f:
            before = json.load(f)
        for key in ("cache", "val_cache", "hidden", "stage1_epochs", "stage2_epochs",
                    "batch_size", "learning_rate"):
            if before.get(key) != getattr(args, key):
                sys.exit(f"--torch_from={args.torch_from}: {key} is {before.get(key)!r}, "
                         f"not {getattr(args, key)!r}")
        if before.get("torch_args", "") != args.torch_args:
            sys.exit(f"--torch_from={args.torch_from}: other --torch_args")
        previous = {r["seed"]: r["torch"] for r in before["runs"]}
        missing = [s for s in seeds if s not in previous]
        if missing:
            sys.exit(f"--torch_from={args.torch_from}: no PyTorch run for seeds {missing}")
    runs = []
    for seed in seeds:
        ours = run_ours(args, seed, os.path.join(args.out, f"ours_seed{seed}"))
        print(f"seed {seed}: ours  MedErr {ours['mean_mederr_deg']:.3f} deg, "
              f"train {ours['train_seconds']:.1f} s (load {ours['load_before']})", flush=True)
        torch_run = previous[seed] if previous else run_torch(args, seed, args.out)
        print(f"seed {seed}: torch MedErr {torch_run['mean_mederr_deg']:.3f} deg, "
              f"train {torch_run['train_seconds']:.1f} s (load {torch_run['load_before']})",
              flush=True)
        runs.append({"seed": seed, "ours": ours, "torch": torch_run})

    ours_m, ours_s = stats([r["ours"]["mean_mederr_deg"] for r in runs])
    torch_m, torch_s = stats([r["torch"]["mean_mederr_deg"] for r in runs])
    ours_t = sum(r["ours"]["train_seconds"] for r in runs)
    torch_t = sum(r["torch"]["train_seconds"] for r in runs)
    ours_w = sum(r["ours"]["wall_seconds"] for r in runs)
    torch_w = sum(r["torch"]["wall_seconds"] for r in runs)
    summary = {
        "commit": commit, "cache": args.cache, "val_cache": args.val_cache,
        "hidden": args.hidden, "seeds": seeds, "stage1_epochs": args.stage1_epochs,
        "stage2_epochs": args.stage2_epochs, "batch_size": args.batch_size,
        "learning_rate": args.learning_rate, "torch_env": args.torch_env,
        "selection": args.selection, "ours_args": args.ours_args,
        "torch_args": args.torch_args, "threads": args.threads,
        "torch_from": args.torch_from,
        "ours_mederr_mean": ours_m, "ours_mederr_std": ours_s,
        "torch_mederr_mean": torch_m, "torch_mederr_std": torch_s,
        "mederr_difference": ours_m - torch_m,
        "within_half_degree": abs(ours_m - torch_m) <= 0.5,
        "speed_ratio_train": torch_t / ours_t, "speed_ratio_wall": torch_w / ours_w,
        "runs": runs, "parity": parity,
    }
    with open(os.path.join(args.out, "torch_comparison.json"), "w") as f:
        json.dump(summary, f, indent=1)

    lines = [f"Commit {commit}; cache {args.cache}, val {args.val_cache}; hidden {args.hidden}; "
             f"{args.stage1_epochs}+{args.stage2_epochs} epochs, batch {args.batch_size}, "
             f"lr {args.learning_rate}; PyTorch {args.torch_env}"
             f"{' (' + ' '.join(k + '=' + v for k, v in TUNED_ENV.items()) + ')' if args.torch_env == 'tuned' else ''}.",
             "",
             "| seed | ours MedErr | torch MedErr | ours train s | torch train s | "
             "ratio (torch/ours) | ours wall s | torch wall s | 1-min load (ours; torch) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in runs:
        o, t = r["ours"], r["torch"]
        lines.append(f"| {r['seed']} | {o['mean_mederr_deg']:.3f} | {t['mean_mederr_deg']:.3f} | "
                     f"{o['train_seconds']:.1f} | {t['train_seconds']:.1f} | "
                     f"{t['train_seconds'] / o['train_seconds']:.2f} | {o['wall_seconds']:.1f} | "
                     f"{t['wall_seconds']:.1f} | {one(o['load_before'])}-{one(o['load_after'])}; "
                     f"{one(t['load_before'])}-{one(t['load_after'])} |")
    lines += ["",
              f"MedErr over {len(seeds)} seeds: ours {ours_m:.3f} +- {ours_s:.3f} deg, "
              f"PyTorch {torch_m:.3f} +- {torch_s:.3f} deg; difference of the means "
              f"{ours_m - torch_m:+.3f} deg ({'within' if abs(ours_m - torch_m) <= 0.5 else 'NOT within'}"
              f" 0.5 deg).",
              f"Speed ratio (PyTorch / ours): training time {torch_t / ours_t:.2f}x, "
              f"process wall time {torch_w / ours_w:.2f}x."]
    if parity:
        lines += ["",
                  f"Parity ({parity['n']} samples of {parity['cache']}, batches of "
                  f"{parity['batch_size']} in cache order, "
                  f"our initial head loaded into PyTorch): largest relative difference of the "
                  f"per-epoch training cost {parity['max_relative_cost_difference']:.2e}, final "
                  f"MedErr ours {parity['ours_mederr_deg']:.3f} deg, PyTorch "
                  f"{parity['torch_mederr_deg']:.3f} deg."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "torch_comparison.md"), "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
