"""The paper's Table I from `openvln eval` result files and `openvln compare --json` rows.

Usage: python3 table1.py EVAL_DIR COMPARE_JSON > table1.md

One table per test split: a row per method and assistance level, SR / OSR / SPL (%) and NE (m)
on Full, Easy and Hard, means over episodes and every training seed found (files NAME-sK beside
NAME); under each level, OpenVLN 25% - SFT 25% in SR with its paired 95% bootstrap interval and
McNemar's p from COMPARE_JSON. Missing results are left out, never filled in.
"""

import glob
import json
import os
import sys

METHODS = [("Random", "random"), ("Fixed", "fixed"), ("CMA 100%", "cma"),
           ("SFT 25%", "sft25"), ("OpenVLN 25%", "openvln25")]
SPLITS = [("Test-Seen", "test_seen"), ("Test-Unseen-Map", "test_unseen_map"),
          ("Test-Unseen-Object", "test_unseen_object")]
LEVELS = ["L1", "L2", "L3"]
SUBSETS = ["Full", "Easy", "Hard"]


def results(eval_dir, name, split, level):
    """Every seed's results of NAME (NAME, NAME-s1, ...) on one split and level."""
    pattern = f"{name}_{split}_{level.lower()}.jsonl"
    files = [os.path.join(eval_dir, pattern)]
    files += sorted(glob.glob(os.path.join(eval_dir, f"{name}-s[0-9]_{split}_{level.lower()}.jsonl")))
    rows, seeds = [], 0
    for f in files:
        found = read(f)
        if found is not None:
            seeds += 1
            rows += found
    return rows, seeds


def read(path):
    """The results in one `openvln eval` file; None when it does not exist."""
    if not os.path.exists(path):
        return None
    return [json.loads(line) for line in open(path) if line.strip()]


def success_rate(rows):
    return 100 * sum(r["metrics"]["success"] for r in rows) / len(rows)


def interval(d):
    """A paired difference from `openvln compare --json` with its interval, * where it excludes 0."""
    star = " *" if d["low"] > 0 or d["high"] < 0 else ""
    return f"{d['diff']:+.1f} [{d['low']:+.1f}, {d['high']:+.1f}]{star}"


def cell(rows):
    if not rows:
        return "-"
    m = [r["metrics"] for r in rows]
    n = len(m)
    sr = success_rate(rows)
    osr = 100 * sum(x["oracle_success"] for x in m) / n
    spl = 100 * sum(x["spl"] for x in m) / n
    ne = sum(x["navigation_error_m"] for x in m) / n
    return f"{sr:.1f} / {osr:.1f} / {spl:.1f} / {ne:.0f}"


def subset(rows, s):
    if s == "Full":
        return rows
    return [r for r in rows if str(r["metrics"]["difficulty"]).lower() == s.lower()]


def main():
    eval_dir, compare = sys.argv[1], sys.argv[2]
    paired = json.load(open(compare)) if os.path.exists(compare) else []
    delta = {}
    for p in paired:
        delta[(str(p["split"]).lower(), str(p["level"]).upper(), p["subset"])] = p
    print("SR / OSR / SPL in %, NE in m, on Full / Easy (< 250 m) / Hard; n is episodes x seeds. "
          "Δ rows: OpenVLN 25% - SFT 25% in SR points, paired over the same episodes and seeds "
          "(OpenVLN's seed s is RL from SFT's seed s: the bootstrap draws them together), with the "
          "bootstrap 95% interval over episodes and seeds (* where it excludes 0) and McNemar's "
          "exact p (which, over several seeds, ignores the spread between them).\n")
    for title, split in SPLITS:
        print(f"### {title}\n")
        print("| method | level | seeds | n | Full | Easy | Hard |")
        print("|---|---|---:|---:|---|---|---|")
        for level in LEVELS:
            for label, name in METHODS:
                rows, seeds = results(eval_dir, name, split, level)
                if not rows:
                    continue
                cells = " | ".join(cell(subset(rows, s)) for s in SUBSETS)
                print(f"| {label} | {level} | {seeds} | {len(rows)} | {cells} |")
            ds = [delta.get((split, level, s)) for s in SUBSETS]
            if any(ds):
                def fmt(d):
                    if d is None:
                        return "-"
                    return f"{interval(d['sr'])}, p {d['mcnemar_sr']['p_value']:.2g}"
                n = ds[0]["sr"]["episodes"] if ds[0] else "-"
                print(f"| **Δ OpenVLN − SFT** | {level} | | {n} | " + " | ".join(fmt(d) for d in ds) + " |")
        print()


if __name__ == "__main__":
    main()
