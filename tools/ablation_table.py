#!/usr/bin/python3
"""The ablation table of scripts/ablate.sh: one row per (experiment, variant),
the mean, the sample standard deviation and the range (min-max) over the
seeds of the mean-over-categories MedErr and Acc@pi/6 that `posereg eval`
wrote to each run's results.json.

  tools/ablation_table.py --runs=OUT/runs.csv --commit=HASH --settings=TEXT \
      --out=OUT/ablation.md
"""
import argparse
import csv
import json
import statistics


def sd(values):
    """Sample standard deviation; 0 for a single seed."""
    return statistics.stdev(values) if len(values) > 1 else 0.0


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--runs", required=True, help="experiment,variant,seed,results CSV")
    p.add_argument("--commit", default="unknown")
    p.add_argument("--settings", default="")
    p.add_argument("--out", required=True)
    args = p.parse_args()

    rows = {}  # (experiment, variant) -> list of (seed, mederr, acc)
    order = []
    with open(args.runs) as f:
        for r in csv.DictReader(f):
            with open(r["results"]) as results:
                run = json.load(results)["runs"][0]
            key = (r["experiment"], r["variant"])
            if key not in rows:
                rows[key] = []
                order.append(key)
            rows[key].append((r["seed"], run["mean_med_err_deg"], run["mean_acc_pi6"],
                              run["num_categories_present"]))

    lines = [f"Commit {args.commit}. {args.settings}.", "",
             "| experiment | variant | seeds | MedErr (deg), mean ± sd | MedErr min-max | "
             "Acc@pi/6, mean ± sd | Acc min-max |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for key in sorted(order, key=lambda k: [o[0] for o in order].index(k[0])):
        values = rows[key]
        med = [v[1] for v in values]
        acc = [v[2] for v in values]
        lines.append(f"| {key[0]} | {key[1]} | {len(values)} | "
                     f"{statistics.mean(med):.2f} ± {sd(med):.2f} | "
                     f"{min(med):.2f}-{max(med):.2f} | "
                     f"{statistics.mean(acc):.3f} ± {sd(acc):.3f} | "
                     f"{min(acc):.3f}-{max(acc):.3f} |")
    categories = {v[3] for values in rows.values() for v in values}
    lines += ["", f"Means over the {', '.join(str(c) for c in sorted(categories))} "
              "categories present in the test set; per-seed, per-category figures in each "
              "run's results.json."]
    text = "\n".join(lines) + "\n"
    with open(args.out, "w") as f:
        f.write(text)
    print(text, end="")


if __name__ == "__main__":
    main()
