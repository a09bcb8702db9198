#!/usr/bin/env python3
"""False-alarm rate of a shadowed fault-free sweep, with its exact (Garwood)
95 % Poisson interval. Reads the sweep's summary.csv (or shard CSVs):

    python3 validation/false-alarm/rate.py DIR/summary.csv [more.csv ...]
"""
import csv
import math
import sys


def poisson_cdf(k, lam):
    term, total = math.exp(-lam), 0.0
    for i in range(k + 1):
        if i > 0:
            term *= lam / i
        total += term
    return total


def solve(f, lo, hi):
    for _ in range(200):
        mid = (lo + hi) / 2
        if f(mid):
            hi = mid
        else:
            lo = mid
    return (lo + hi) / 2


def interval(k, alpha=0.05):
    """Exact 95 % interval of a Poisson mean given k events."""
    lower = 0.0 if k == 0 else solve(lambda l: 1 - poisson_cdf(k - 1, l) >= alpha / 2, 0.0, 10.0 * k + 10)
    upper = solve(lambda l: poisson_cdf(k, l) <= alpha / 2, 0.0, 10.0 * k + 10)
    return lower, upper


def main():
    runs, alarms, hours, bad = 0, 0, 0.0, []
    for path in sys.argv[1:]:
        for row in csv.DictReader(open(path)):
            if row["status"] != "ok":
                bad.append(row["name"])
                continue
            if int(row["faults"]) != 0:
                sys.exit(f"{path}: run {row['name']} has {row['faults']} fault labels; this is a fault-free study")
            runs += 1
            alarms += int(row["false_alarms"])
            hours += float(row["scored_h"])
    if bad:
        sys.exit(f"runs not ok: {', '.join(bad)}")
    lo, hi = interval(alarms)
    print(f"runs: {runs}, scored hours: {hours:.3f}, false alarms: {alarms}")
    print(f"rate: {alarms / hours:.4f} per hour, 95 % Poisson interval [{lo / hours:.4f}, {hi / hours:.4f}] per hour")


if __name__ == "__main__":
    main()
