#!/usr/bin/env python3
"""Rows of the table in ../011-admm-gains-and-rho.md from admm_experiment's JSON lines.

usage: table.py NAME=FILE.json ...
"""
import json
import sys

for arg in sys.argv[1:]:
    name, path = arg.split("=", 1)
    rows = [json.loads(l) for l in open(path) if l.strip().startswith("{")]
    rows = [r for r in rows if "seed" in r]
    if not rows:
        print(f"| {name} | (no result) |")
        continue
    costs = "; ".join(
        f"s{r['seed']}: {r['admm']['expected_cost']:.3e} vs {r['regression_gains']['expected_cost']:.3e}"
        for r in rows
    )
    ratios = [r["ratio"] for r in rows]
    gains = "; ".join(
        f"{r['shoulder_gain']['admm'] / r['shoulder_gain']['optimal']:.3f}" for r in rows
    )
    fig5 = []
    for r in rows:
        it = r["iterations"]
        if not it:
            continue
        l0, l1 = it[0]["task_cost"], it[-1]["task_cost"]
        r0, r1 = it[0]["reconstruction_cost"], it[-1]["reconstruction_cost"]
        c = r["curve"]
        best = min(range(len(c)), key=lambda k: c[k])
        fb = max(i["gain_fallbacks"] for i in it)
        rho = it[-1]["rho"]
        fig5.append(
            f"s{r['seed']}: L {l0:.4e}→{l1:.4e} ({(l1 / l0 - 1) * 100:+.1f} %), R {r0:.3g}→{r1:.3g}, "
            f"test cost ({r['curve_trials']}) it0 {c[0]:.4e}, it1 {c[1]:.4e}, last {c[-1]:.4e}, best it{best}; "
            f"fallbacks ≤ {fb}/100; final ρ {rho:.3g}"
        )
    print(
        f"| {name} | {costs} (ADMM/R+G {', '.join(f'{x:.3f}' for x in ratios)}) | {gains} | {'<br>'.join(fig5)} |"
    )
