"""Recomputes every statistic of `telestudy report --format json` with SciPy, from the SQL
views alone, and compares (1e-9, relative to the larger of 1 and the value).

usage: report_check.py STUDY_DB REPORT_JSON two|one [evaluator|ranking]
The last argument is the unit the rank tests were asked to block on (default evaluator).
Prints one line per disagreement and exits 1 if there is any; prints the count checked.
"""
import json
import math
import sqlite3
import sys

import numpy as np
from scipy import stats

db, report_path, sided = sys.argv[1], sys.argv[2], sys.argv[3]
rank_unit = sys.argv[4] if len(sys.argv) > 4 else "evaluator"
rep = json.load(open(report_path))
con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
CONTROLLERS = ["mimic", "knitro", "intent"]
PAIRS = [("mimic", "knitro"), ("mimic", "intent"), ("knitro", "intent")]
TASKS = ["use", "transfer", "handover"]
SCOPES = TASKS + ["all"]
bad = []
checked = 0


def same(where, ours, theirs):
    global checked
    checked += 1
    if theirs is None or (isinstance(theirs, float) and math.isnan(theirs)):
        if ours is not None:
            bad.append(f"{where}: ours {ours}, SciPy gives no number")
        return
    if ours is None:
        bad.append(f"{where}: ours null, SciPy {theirs}")
        return
    if abs(ours - theirs) > 1e-9 * max(1.0, abs(theirs)):
        bad.append(f"{where}: ours {ours!r}, SciPy {theirs!r}")


def p_of(two):
    return two / 2 if sided == "one" else two


def units(where, row, unit, n):
    """The row's unit and count of units, exactly."""
    global checked
    checked += 1
    if (row["unit"], row["n_units"]) != (unit, n):
        bad.append(f"{where}: unit {row['unit']} × {row['n_units']}, expected {unit} × {n}")


def lsd(where, data, rows, match, unit):
    """Fisher's LSD on the rank sums of `data` ranked within each block (Conover's variance)."""
    ranked = np.array([stats.rankdata(r) for r in data])
    bk, k = ranked.shape
    sums = ranked.sum(axis=0)
    A = (ranked ** 2).sum()
    df = (bk - 1) * (k - 1)
    var = 2 * (bk * A - (sums ** 2).sum()) / df
    for a, b in PAIRS:
        t = next(x for x in rows if match(x, a, b))
        units(f"{where} {a}-{b}", t, unit, bk)
        if var > 0:
            i, j = CONTROLLERS.index(a), CONTROLLERS.index(b)
            # Rust orders the pair by treatment index in CONTROLLERS; the statistic's sign
            # follows (sums[min] - sums[max]).
            lo, hi = min(i, j), max(i, j)
            st = (sums[lo] - sums[hi]) / math.sqrt(var)
            same(f"{where} {a}-{b} statistic", t["statistic"], st)
            same(f"{where} {a}-{b} df", t["df"], float(df))
            same(f"{where} {a}-{b} p", t["p"], 2 * stats.t.sf(abs(st), df))
        else:
            same(f"{where} {a}-{b} statistic", t["statistic"], None)


trials = con.execute(
    "SELECT controller, task, success, completion_s FROM trial_results WHERE training = 0"
).fetchall()


def cell(c, scope):
    return [t for t in trials if t[0] == c and (scope == "all" or t[1] == scope)]


z = stats.norm.ppf(0.975)
rows = {(r["task"], r["controller"]): r for r in rep["success"]}
for scope in SCOPES:
    for c in CONTROLLERS:
        ts = cell(c, scope)
        n, x = len(ts), sum(1 for t in ts if t[2])
        r = rows[(scope, c)]
        assert r["n"] == n and r["successes"] == x, (scope, c, r, n, x)
        if n:
            nt = n + z * z
            pt = (x + z * z / 2) / nt
            h = z * math.sqrt(pt * (1 - pt) / nt)
            same(f"success {scope} {c} laplace", r["laplace"], (x + 1) / (n + 2))
            same(f"success {scope} {c} ci_low", r["ci_low"], max(0.0, pt - h))
            same(f"success {scope} {c} ci_high", r["ci_high"], min(1.0, pt + h))
    times = {
        c: [t[3] for t in cell(c, scope) if t[2] and t[3] is not None] for c in CONTROLLERS
    }
    for c in CONTROLLERS:
        r = next(m for m in rep["time"] if m["subject"] == scope and m["controller"] == c)
        t = np.log(np.array(times[c], dtype=float))
        if len(t) >= 2:
            half = stats.t.ppf(0.975, len(t) - 1) * t.std(ddof=1) / math.sqrt(len(t))
            same(f"time {scope} {c} mean", r["mean"], math.exp(t.mean()))
            same(f"time {scope} {c} ci_low", r["ci_low"], math.exp(t.mean() - half))
            same(f"time {scope} {c} ci_high", r["ci_high"], math.exp(t.mean() + half))
        else:
            same(f"time {scope} {c} mean", r["mean"], None)
    for a, b in PAIRS:
        r = next(
            t for t in rep["success_tests"] if t["subject"] == scope and (t["a"], t["b"]) == (a, b)
        )
        xa = [t[2] for t in cell(a, scope)]
        xb = [t[2] for t in cell(b, scope)]
        units(f"success test {scope} {a}-{b}", r, "trial", len(xa) + len(xb))
        table = np.array([[sum(xa), len(xa) - sum(xa)], [sum(xb), len(xb) - sum(xb)]])
        if table.sum(axis=0).min() > 0 and table.sum(axis=1).min() > 0:
            chi2 = stats.chi2_contingency(table, correction=False)[0]
            nn = table.sum()
            stat = chi2 * (nn - 1) / nn
            same(f"success test {scope} {a}-{b} statistic", r["statistic"], stat)
            same(f"success test {scope} {a}-{b} p", r["p"], p_of(stats.chi2.sf(stat, 1)))
        else:
            same(f"success test {scope} {a}-{b} statistic", r["statistic"], None)
        r = next(
            t for t in rep["time_tests"] if t["subject"] == scope and (t["a"], t["b"]) == (a, b)
        )
        la, lb = np.log(times[a]), np.log(times[b])
        units(f"time test {scope} {a}-{b}", r, "trial", len(la) + len(lb))
        if len(la) >= 2 and len(lb) >= 2 and (la.var(ddof=1) + lb.var(ddof=1)) > 0:
            w = stats.ttest_ind(la, lb, equal_var=False)
            same(f"time test {scope} {a}-{b} statistic", r["statistic"], float(w.statistic))
            same(f"time test {scope} {a}-{b} df", r["df"], float(w.df))
            same(f"time test {scope} {a}-{b} p", r["p"], p_of(float(w.pvalue)))
        else:
            same(f"time test {scope} {a}-{b} statistic", r["statistic"], None)

answers = con.execute("SELECT controller, item, value FROM likert_answers").fetchall()
for item in sorted({a[1] for a in answers}):
    vals = {c: np.array([a[2] for a in answers if a[0] == c and a[1] == item], dtype=float) for c in CONTROLLERS}
    for c in CONTROLLERS:
        r = next(m for m in rep["likert"] if m["subject"] == item and m["controller"] == c)
        v = vals[c]
        if len(v) >= 2:
            half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
            same(f"likert {item} {c} mean", r["mean"], v.mean())
            same(f"likert {item} {c} ci_low", r["ci_low"], v.mean() - half)
            same(f"likert {item} {c} ci_high", r["ci_high"], v.mean() + half)
    for a, b in PAIRS:
        r = next(t for t in rep["likert_tests"] if t["subject"] == item and (t["a"], t["b"]) == (a, b))
        va, vb = vals[a], vals[b]
        units(f"likert test {item} {a}-{b}", r, "trial", len(va) + len(vb))
        if len(va) >= 2 and len(vb) >= 2 and (va.var(ddof=1) + vb.var(ddof=1)) > 0:
            w = stats.ttest_ind(va, vb, equal_var=False)
            same(f"likert test {item} {a}-{b} statistic", r["statistic"], float(w.statistic))
            same(f"likert test {item} {a}-{b} p", r["p"], p_of(float(w.pvalue)))
        else:
            same(f"likert test {item} {a}-{b} statistic", r["statistic"], None)

ranks = con.execute(
    "SELECT evaluator, set_id, task, criterion, controller, rank FROM rankings_long"
).fetchall()
for crit in sorted({r[3] for r in ranks}):
    for scope in SCOPES:
        sel = [r for r in ranks if r[3] == crit and (scope == "all" or r[2] == scope)]
        for c in CONTROLLERS:
            row = next(
                x for x in rep["rankings"]
                if (x["criterion"], x["task"], x["controller"]) == (crit, scope, c)
            )
            for k, name in [(1, "first"), (2, "second"), (3, "third")]:
                n = sum(1 for r in sel if r[4] == c and r[5] == k)
                assert row[name] == n, (crit, scope, c, name, row[name], n)
        blocks = {}
        for r in sel:
            blocks.setdefault((r[0], r[1]), {})[r[4]] = r[5]
        full = [(key[0], [b[c] for c in CONTROLLERS]) for key, b in blocks.items() if len(b) == 3]
        if rank_unit == "ranking":
            data = np.array([r for _, r in full], dtype=float)
        else:
            # Each evaluator's mean rank per controller over their rankings in the scope.
            by = {}
            for who, r in full:
                by.setdefault(who, []).append(r)
            data = np.array([np.mean(np.array(v, dtype=float), axis=0) for v in by.values()])
        fr = next(
            t for t in rep["ranking_tests"]
            if (t["subject"], t["task"], t["test"]) == (crit, scope, "friedman")
        )
        units(f"friedman {crit} {scope}", fr, rank_unit, len(data))
        if len(data) >= 2:
            f = stats.friedmanchisquare(*data.T)
            same(f"friedman {crit} {scope} statistic", fr["statistic"], float(f.statistic))
            same(f"friedman {crit} {scope} p", fr["p"], float(f.pvalue))
            lsd(f"lsd {crit} {scope}", data, rep["ranking_tests"],
                lambda x, a, b: (x["subject"], x["task"], x["test"], x["a"], x["b"])
                == (crit, scope, "fisher lsd on rank sums", a, b), rank_unit)

# The within-subject analysis: each operator's value per controller (Mimic's blocks pooled),
# Friedman over the operators with all three, paired t over the operators with both.
by_op = {}
for row in con.execute(
    "SELECT participant, controller, task, success, completion_s FROM trial_results "
    "WHERE training = 0"
):
    by_op.setdefault(row[0], []).append(row[1:])
answers_by_op = {}
for row in con.execute("SELECT participant, controller, item, value FROM likert_answers"):
    answers_by_op.setdefault(row[0], []).append(row[1:])
operators = list(dict.fromkeys(list(by_op) + list(answers_by_op)))


def op_value(who, c, measure, scope):
    if measure in ("success", "log_time"):
        ts = [t for t in by_op.get(who, []) if t[0] == c and (scope == "all" or t[1] == scope)]
        if measure == "success":
            return sum(1 for t in ts if t[2]) / len(ts) if ts else None
        logs = [math.log(t[3]) for t in ts if t[2] and t[3] is not None]
        return sum(logs) / len(logs) if logs else None
    v = [a[2] for a in answers_by_op.get(who, []) if a[0] == c and a[1] == measure]
    return sum(v) / len(v) if v else None


measures = [(m, scope) for m in ("success", "log_time") for scope in SCOPES]
measures += [(item, "all") for item in sorted({a[1] for a in answers})]
for measure, scope in measures:
    vals = {who: [op_value(who, c, measure, scope) for c in CONTROLLERS] for who in operators}
    for i, c in enumerate(CONTROLLERS):
        v = np.array([x[i] for x in vals.values() if x[i] is not None], dtype=float)
        r = next(
            x for x in rep["operators"]
            if (x["measure"], x["task"], x["controller"]) == (measure, scope, c)
        )
        assert r["operators"] == len(v), (measure, scope, c, r, len(v))
        if len(v) >= 2:
            half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
            same(f"operators {measure} {scope} {c} mean", r["mean"], v.mean())
            same(f"operators {measure} {scope} {c} ci_low", r["ci_low"], v.mean() - half)
            same(f"operators {measure} {scope} {c} ci_high", r["ci_high"], v.mean() + half)
    full = np.array([x for x in vals.values() if None not in x], dtype=float)
    fr = next(
        t for t in rep["operator_tests"]
        if (t["subject"], t["task"], t["test"]) == (measure, scope, "friedman")
    )
    units(f"operator friedman {measure} {scope}", fr, "operator", len(full))
    ranked = np.array([stats.rankdata(r) for r in full]) if len(full) else full
    if len(full) >= 2 and not all(len(set(r)) == 1 for r in ranked.tolist()):
        f = stats.friedmanchisquare(*full.T)
        same(f"operator friedman {measure} {scope} statistic", fr["statistic"], float(f.statistic))
        same(f"operator friedman {measure} {scope} p", fr["p"], float(f.pvalue))
    else:
        same(f"operator friedman {measure} {scope} statistic", fr["statistic"], None)
    for a, b in PAIRS:
        i, j = CONTROLLERS.index(a), CONTROLLERS.index(b)
        pairs = [(x[i], x[j]) for x in vals.values() if x[i] is not None and x[j] is not None]
        t = next(
            x for x in rep["operator_tests"]
            if (x["subject"], x["task"], x["test"], x["a"], x["b"])
            == (measure, scope, "paired t", a, b)
        )
        units(f"paired {measure} {scope} {a}-{b}", t, "operator", len(pairs))
        d = np.array([p - q for p, q in pairs], dtype=float)
        if len(d) >= 2 and d.std(ddof=1) > 0:
            w = stats.ttest_rel([p for p, _ in pairs], [q for _, q in pairs])
            same(f"paired {measure} {scope} {a}-{b} statistic", t["statistic"], float(w.statistic))
            same(f"paired {measure} {scope} {a}-{b} df", t["df"], float(len(d) - 1))
            same(f"paired {measure} {scope} {a}-{b} p", t["p"], p_of(float(w.pvalue)))
        else:
            same(f"paired {measure} {scope} {a}-{b} statistic", t["statistic"], None)

for line in bad:
    print(line)
print(f"checked {checked} numbers, {len(bad)} disagree")
sys.exit(1 if bad else 0)
