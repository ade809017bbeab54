#!/usr/bin/env python3
"""Sums an Nsight Compute CSV log (ncu --csv --metrics gpu__time_duration.sum
--log-file LOG) by kernel into a Markdown table: launches, mean and total
time, share of all kernel time. pipelines/gpu/gpu-run.sh's profile stage runs it.

    kernel-profile.py LOG [TITLE]
"""
import csv
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit("usage: kernel-profile.py LOG [TITLE]")
    title = sys.argv[2] if len(sys.argv) > 2 else "Kernels"
    with open(sys.argv[1], newline="") as f:
        rows = list(csv.reader(line for line in f if line.startswith('"')))
    if not rows:
        sys.exit("no kernel records in " + sys.argv[1])
    head = rows[0]
    name_at, metric_at, unit_at, value_at = (head.index(k) for k in ("Kernel Name", "Metric Name", "Metric Unit",
                                                                      "Metric Value"))
    scale = {"nsecond": 1e-3, "ns": 1e-3, "usecond": 1.0, "us": 1.0, "msecond": 1e3, "ms": 1e3}
    kernels = {}
    for r in rows[1:]:
        if len(r) <= value_at or r[metric_at] != "gpu__time_duration.sum":
            continue
        us = float(r[value_at].replace(",", "")) * scale.get(r[unit_at], 1e-3)
        k = kernels.setdefault(r[name_at], [0, 0.0])
        k[0] += 1
        k[1] += us
    total = sum(t for _, t in kernels.values())
    print(f"### {title}\n")
    print("| kernel | launches | mean us | total us | share |")
    print("| --- | --- | --- | --- | --- |")
    for name, (n, t) in sorted(kernels.items(), key=lambda kv: -kv[1][1]):
        print(f"| `{name}` | {n} | {t / n:.1f} | {t:.0f} | {100.0 * t / total:.1f} % |")


if __name__ == "__main__":
    main()
