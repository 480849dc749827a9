"""Checks `telestudy power --format json` for two independent proportions (run with --icc 0, so
an operator's trials are independent): the per-task success tests' simulated power against
(1) the exact power of the N-1 chi-squared test, by enumerating both binomials, every test at
every n; (2) the closed-form normal approximation, statsmodels' NormalIndPower with Cohen's h,
where it applies: equal groups (KNITRO against Intent) with n*p*(1-p) >= 10 in both.
Each agreement is within the Monte-Carlo interval, the intervals simultaneous over the checks
(adjusted Wald at 1 - 0.05/k: k intervals at 95 % each would miss one in twenty by chance).

usage: power_check.py POWER_JSON
Prints one line per disagreement and exits 1 if there is any; prints the count checked.
"""
import json
import math
import sys

import numpy as np
from scipy import stats
from statsmodels.stats.power import NormalIndPower
from statsmodels.stats.proportion import proportion_effectsize

rep = json.load(open(sys.argv[1]))
assert rep["effects"]["success_shares"] == {"operator": 0.0, "operator_controller": 0.0}, \
    "run with --icc 0"
rates, trials = rep["effects"]["success"], rep["design"]["trials"]
alpha = rep["config"]["alpha"]
assert rep["config"]["sided"] == "two"
CONTROLLERS = ["mimic", "knitro", "intent"]
TASKS = ["use", "transfer", "handover"]


def exact(p1, n1, p2, n2):
    """P(reject) of the N-1 chi-squared test at alpha, both binomials enumerated."""
    x1, x2 = np.arange(n1 + 1), np.arange(n2 + 1)
    w = np.outer(stats.binom.pmf(x1, n1, p1), stats.binom.pmf(x2, n2, p2))
    a, c = np.meshgrid(x1, x2, indexing="ij")
    b, d, n = n1 - a, n2 - c, n1 + n2
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    with np.errstate(all="ignore"):
        chi = np.where(margins > 0, n * (a * d - b * c) ** 2 / margins * (n - 1) / n, 0.0)
    return float((w * ((margins > 0) & (stats.chi2.sf(chi, 1) < alpha))).sum())


cases = []
for r in rep["power"]:
    if r["table"] != "success_tests" or r["task"] == "all":
        continue
    i, j, t = CONTROLLERS.index(r["a"]), CONTROLLERS.index(r["b"]), TASKS.index(r["task"])
    p1, p2 = rates[i][t], rates[j][t]
    n1, n2 = trials[i] * r["n"], trials[j] * r["n"]
    cases.append((f"{r['task']} {r['a']}-{r['b']} n={r['n']} exact", r, exact(p1, n1, p2, n2)))
    if n1 == n2 and min(n1 * p1 * (1 - p1), n2 * p2 * (1 - p2)) >= 10:
        h = proportion_effectsize(p1, p2)
        closed = NormalIndPower().power(effect_size=h, nobs1=n1, alpha=alpha, ratio=n2 / n1)
        cases.append((f"{r['task']} {r['a']}-{r['b']} n={r['n']} NormalIndPower", r, closed))

z = stats.norm.ppf(1 - 0.025 / len(cases))
bad = []
for where, r, expected in cases:
    n = r["replicates"] + z * z
    c = (r["rejected"] + z * z / 2) / n
    half = z * math.sqrt(c * (1 - c) / n)
    if not (c - half <= expected <= c + half):
        bad.append(f"{where}: simulated {r['power']:.4f} [{c - half:.4f}, {c + half:.4f}], expected {expected:.4f}")
for line in bad:
    print(line)
closed = sum(1 for w, _, _ in cases if w.endswith("NormalIndPower"))
print(f"checked {len(cases)} powers ({closed} against NormalIndPower), {len(bad)} disagree")
sys.exit(1 if bad else 0)
