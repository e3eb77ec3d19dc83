"""The paper's Table II (the r_level ablation) from `openvln eval` result files and the pooled
`openvln compare --json` rows of r_level r against 5.

Usage: python3 table2.py EVAL_DIR KEEP_DIR > table2.md

A row per r_level (1, 3, 5, inf) and test split at L1, Full: SR of each RL run (RL seeds 0, 1,
2 from the same SFT and value models: openvln25-rR-rlK beside openvln25-rlK for r_level 5), the
mean SR / OSR / SPL / NE over the runs, and r - 5 in SR with the bootstrap 95% interval over
episodes and RL runs from KEEP_DIR/ablation-rR-pooled.json. Missing results are left out.
"""

import json
import os
import sys

from table1 import cell, interval, read, success_rate

R_LEVELS = ["1", "3", "5", "inf"]
RL_SEEDS = [0, 1, 2]
SPLITS = [("Test-Seen", "test_seen"), ("Test-Unseen-Map", "test_unseen_map"),
          ("Test-Unseen-Object", "test_unseen_object")]


def name(r, rl_seed):
    base = "openvln25" if r == "5" else f"openvln25-r{r}"
    return base if rl_seed == 0 else f"{base}-rl{rl_seed}"


def main():
    eval_dir, keep = sys.argv[1], sys.argv[2]
    pooled = {}
    for r in R_LEVELS:
        f = os.path.join(keep, f"ablation-r{r}-pooled.json")
        if os.path.exists(f):
            for p in json.load(open(f)):
                if p["level"] == "L1" and p["subset"] == "Full":
                    pooled[(r, p["split"])] = p["sr"]
    print("L1, Full. SR of each RL run (RL seeds 0 / 1 / 2, all from the seed-0 SFT and value "
          "models), then the mean over the runs of SR / OSR / SPL (%) and NE (m), and r_level - 5 "
          "in SR points with the bootstrap 95% interval over episodes and RL runs (* where it "
          "excludes 0); r_level 5 is the main run.\n")
    for title, split in SPLITS:
        print(f"### {title}\n")
        print("| r_level | SR per RL seed | runs | SR / OSR / SPL / NE (mean) | ΔSR vs 5 |")
        print("|---|---|---:|---|---|")
        for r in R_LEVELS:
            runs = [read(os.path.join(eval_dir, f"{name(r, s)}_{split}_l1.jsonl"))
                    for s in RL_SEEDS]
            per_seed = " / ".join("-" if m is None else f"{success_rate(m):.1f}" for m in runs)
            done = [x for m in runs if m for x in m]
            if not done:
                continue
            d = pooled.get((r, split))
            if d is None:
                delta = "(main)" if r == "5" else "-"
            else:
                delta = interval(d)
            print(f"| {r} | {per_seed} | {sum(m is not None for m in runs)} | {cell(done)} | {delta} |")
        print()


if __name__ == "__main__":
    main()
