#!/usr/bin/python3
"""Our Adam against PyTorch's on several synthetic caches, in one command
(docs/solvers.md, "Adam against PyTorch"):

    /usr/bin/python3 tools/adam_torch_suite.py --posereg=BUILD/posereg --out=DIR \
        [--seeds=1,2,3] [--caches=a128,b1024,c256u] [--threads=1]

For every cache of SUITE it writes the training and validation caches with
`posereg synth-cache` (kept in DIR/caches and reused), runs
tools/compare_with_torch.py on them (our `fit --solver=adam` and
tools/torch_head_trainer.py at the same recipe, last iterate on both sides,
every seed), then the step-by-step parity check (same initial head, rows in
cache order, mini-batches with a partial last one) on PARITY, and prints
one Markdown table: per cache, the mean +- sd over the seeds of the mean
validation MedErr over the categories, ours and PyTorch's, and the
difference of the means. DIR/suite.json holds everything.
Needs PyTorch, SciPy and h5py (scripts/install_deps.sh --tools).
"""

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# name -> synth-cache flags (shared by train and val but the sample seed and
# size) and the head. a128 is issue 15's "3 categories x 3000 rows, 128-d";
# b1024 is docs/solvers.md section 1's cache; c256u a narrow embedding of
# uniform rotations with more noise.
SUITE = {
    "a128": {"class_names": "car,chair,sofa", "train": 3000, "val": 500,
             "feature_dim": 128, "embedding_dim": 64, "noise_sigma": 0.05,
             "embedding_seed": 21, "sample_seeds": (22, 23), "uniform": False,
             "hidden": "256,64"},
    "b1024": {"class_names": "car,chair", "train": 2000, "val": 500,
              "feature_dim": 1024, "embedding_dim": 64, "noise_sigma": 0.05,
              "embedding_seed": 1, "sample_seeds": (2, 3), "uniform": False,
              "hidden": "256,64"},
    "c256u": {"class_names": "car,bottle", "train": 1500, "val": 300,
              "feature_dim": 256, "embedding_dim": 16, "noise_sigma": 0.1,
              "embedding_seed": 31, "sample_seeds": (32, 33), "uniform": True,
              "hidden": "256,64"},
}
# One category, 300 rows: with batches of 64 the last one has 44 rows.
PARITY = {"class_names": "car", "rows": 300, "feature_dim": 128, "embedding_dim": 64,
          "noise_sigma": 0.05, "embedding_seed": 21, "sample_seed": 24, "uniform": False,
          "hidden": "256,64"}


def synth(posereg, path, spec, n, sample_seed):
    if os.path.exists(path):
        return
    cmd = [posereg, "synth-cache", f"--out={path}", f"--class_names={spec['class_names']}",
           f"--samples_per_class={n}", f"--feature_dim={spec['feature_dim']}",
           f"--embedding_dim={spec['embedding_dim']}", f"--noise_sigma={spec['noise_sigma']}",
           f"--embedding_seed={spec['embedding_seed']}", f"--sample_seed={sample_seed}",
           f"--uniform_rotations={'true' if spec['uniform'] else 'false'}"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def describe(spec):
    k = len(spec["class_names"].split(","))
    return (f"{k} x {spec['train']} rows, {spec['feature_dim']}-d, embedding "
            f"{spec['embedding_dim']}, noise {spec['noise_sigma']}"
            f"{', uniform rotations' if spec['uniform'] else ''}")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--posereg", default=os.path.join(ROOT, "build", "posereg"))
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", default="1,2,3")
    p.add_argument("--caches", default=",".join(SUITE))
    p.add_argument("--hidden", default="",
                   help="head for every cache (default: each cache's own)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--ours_args", default="")
    p.add_argument("--torch_args", default="")
    p.add_argument("--skip_parity", action="store_true")
    p.add_argument("--torch_from", default="",
                   help="an earlier suite's DIR: reuse its PyTorch runs (only ours rerun)")
    args = p.parse_args()
    caches_dir = os.path.join(args.out, "caches")
    os.makedirs(caches_dir, exist_ok=True)
    compare = os.path.join(ROOT, "tools", "compare_with_torch.py")
    common = [f"--posereg={args.posereg}", f"--threads={args.threads}",
              f"--ours_args={args.ours_args}", f"--torch_args={args.torch_args}"]
    results = {}
    for name in args.caches.split(","):
        spec = SUITE[name]
        train = os.path.join(caches_dir, f"{name}_train.h5")
        val = os.path.join(caches_dir, f"{name}_val.h5")
        synth(args.posereg, train, spec, spec["train"], spec["sample_seeds"][0])
        synth(args.posereg, val, spec, spec["val"], spec["sample_seeds"][1])
        out = os.path.join(args.out, name)
        hidden = args.hidden or spec["hidden"]
        print(f"== {name}: {describe(spec)}, head {hidden}", flush=True)
        reuse = ([f"--torch_from={os.path.join(args.torch_from, name, 'torch_comparison.json')}"]
                 if args.torch_from else [])
        if args.torch_from:
            # The earlier suite's caches (the same files, so the check of the
            # paths in compare_with_torch.py holds).
            train = os.path.join(args.torch_from, "caches", f"{name}_train.h5")
            val = os.path.join(args.torch_from, "caches", f"{name}_val.h5")
        subprocess.run([sys.executable, compare, f"--cache={train}", f"--val_cache={val}",
                        f"--hidden={hidden}", f"--seeds={args.seeds}", f"--out={out}"] + common +
                       reuse, check=True)
        with open(os.path.join(out, "torch_comparison.json")) as f:
            results[name] = json.load(f)
        results[name]["description"] = describe(spec)
    parity = None
    if not args.skip_parity:
        path = os.path.join(caches_dir, "parity.h5")
        spec = dict(PARITY, train=PARITY["rows"])
        synth(args.posereg, path, spec, PARITY["rows"], PARITY["sample_seed"])
        out = os.path.join(args.out, "parity")
        subprocess.run([sys.executable, compare, f"--cache={path}", f"--val_cache={path}",
                        f"--parity_cache={path}", "--skip_seeds", f"--hidden={PARITY['hidden']}",
                        f"--seeds={args.seeds.split(',')[0]}", f"--out={out}"] + common,
                       check=True)
        with open(os.path.join(out, "parity.json")) as f:
            parity = json.load(f)

    lines = ["| cache | head | seeds | ours MedErr (deg) | PyTorch MedErr (deg) | ours - PyTorch |",
             "|---|---|---|---:|---:|---:|"]
    for name, r in results.items():
        lines.append(f"| {name}: {r['description']} | {r['hidden']} | "
                     f"{','.join(str(s) for s in r['seeds'])} | "
                     f"{r['ours_mederr_mean']:.2f} +- {r['ours_mederr_std']:.2f} | "
                     f"{r['torch_mederr_mean']:.2f} +- {r['torch_mederr_std']:.2f} | "
                     f"{r['mederr_difference']:+.2f} |")
    if parity:
        lines += ["", f"Parity ({parity['n']} rows, batches of {parity['batch_size']} in cache "
                      f"order, same initial head, {len(parity['epochs'])} epochs): largest "
                      f"relative difference of the per-epoch training cost "
                      f"{parity['max_relative_cost_difference']:.2e}; final MedErr ours "
                      f"{parity['ours_mederr_deg']:.3f}, PyTorch "
                      f"{parity['torch_mederr_deg']:.3f} deg."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "suite.json"), "w") as f:
        json.dump({"caches": results, "parity": parity, "suite": SUITE}, f, indent=1)
    with open(os.path.join(args.out, "suite.md"), "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
