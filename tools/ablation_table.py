#!/usr/bin/python3
"""The ablation table of scripts/ablate.sh: one row per (experiment, variant),
the mean, the sample standard deviation and the range (min-max) over the
seeds of the mean-over-categories MedErr and Acc@pi/6 that `posereg eval`
wrote to each run's results.json; with --per_category, a second table of
each category's MedErr, mean over the seeds.

  tools/ablation_table.py --runs=OUT/runs.csv --commit=HASH --settings=TEXT \
      [--per_category] --out=OUT/ablation.md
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
    p.add_argument("--per_category", action="store_true",
                   help="also a table of per-category MedErr (mean over seeds)")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    per_category = {}  # (experiment, variant) -> {category: [MedErr per seed]}

    rows = {}  # (experiment, variant) -> list of (seed, mederr, acc)
    order = []
    with open(args.runs) as f:
        for r in csv.DictReader(f):
            with open(r["results"]) as results:
                run = json.load(results)["runs"][0]
            key = (r["experiment"], r["variant"])
            for category, metrics in run["per_category"].items():
                if metrics is not None:
                    per_category.setdefault(key, {}).setdefault(category, []).append(
                        metrics["med_err_deg"])
            if key not in rows:
                rows[key] = []
                order.append(key)
            rows[key].append((r["seed"], run["mean_med_err_deg"], run["mean_acc_pi6"],
                              run["num_categories_present"], run.get("mean_acc_pi18"),
                              float(r["seconds"]) if r.get("seconds") else None,
                              int(r["parameters"]) if r.get("parameters") else None))

    # Optional columns, shown when every run has them: Acc@pi/18 (eval since
    # 3749032), the fit's wall time and the parameters per head (runs.csv
    # columns "seconds" and "parameters", as scripts/heads_bench.sh writes).
    every = lambda i: all(v[i] is not None for values in rows.values() for v in values)
    has_pi18, has_seconds, has_parameters = every(4), every(5), every(6)
    header = ("| experiment | variant | seeds | MedErr (deg), mean ± sd | MedErr min-max | "
              "Acc@pi/6, mean ± sd | Acc min-max |")
    rule = "|---|---|---:|---:|---:|---:|---:|"
    for shown, title in ((has_pi18, " Acc@pi/18, mean ± sd |"),
                         (has_seconds, " fit seconds, mean |"),
                         (has_parameters, " parameters per head |")):
        if shown:
            header += title
            rule += "---:|"
    lines = [f"Commit {args.commit}. {args.settings}.", "", header, rule]
    for key in sorted(order, key=lambda k: [o[0] for o in order].index(k[0])):
        values = rows[key]
        med = [v[1] for v in values]
        acc = [v[2] for v in values]
        line = (f"| {key[0]} | {key[1]} | {len(values)} | "
                f"{statistics.mean(med):.2f} ± {sd(med):.2f} | "
                f"{min(med):.2f}-{max(med):.2f} | "
                f"{statistics.mean(acc):.3f} ± {sd(acc):.3f} | "
                f"{min(acc):.3f}-{max(acc):.3f} |")
        if has_pi18:
            pi18 = [v[4] for v in values]
            line += f" {statistics.mean(pi18):.3f} ± {sd(pi18):.3f} |"
        if has_seconds:
            line += f" {statistics.mean(v[5] for v in values):.1f} |"
        if has_parameters:
            line += f" {values[0][6]:,} |".replace(",", " ")
        lines.append(line)
    categories = {v[3] for values in rows.values() for v in values}
    lines += ["", f"Means over the {', '.join(str(c) for c in sorted(categories))} "
              "categories present in the test set; per-seed, per-category figures in each "
              "run's results.json."]
    if args.per_category:
        categories_seen = []
        for key in order:
            for c in per_category.get(key, {}):
                if c not in categories_seen:
                    categories_seen.append(c)
        lines += ["", "MedErr per category (deg), mean over the seeds:", "",
                  "| experiment | variant | " + " | ".join(categories_seen) + " |",
                  "|---|---|" + "---:|" * len(categories_seen)]
        for key in order:
            cells = [f"{statistics.mean(per_category[key][c]):.1f}"
                     if c in per_category.get(key, {}) else "-" for c in categories_seen]
            lines.append(f"| {key[0]} | {key[1]} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    with open(args.out, "w") as f:
        f.write(text)
    print(text, end="")


if __name__ == "__main__":
    main()
