"""Side-by-side: telestudy's KNITRO/Intent solver against SciPy on the same problems.

Rebuilds the objective independently from `telestudy model show` (so it also checks that the
reported p_human, p_robot and objective are what the model says), solves every problem with
SciPy's SLSQP (analytic gradient, SciPy's default settings: ftol 1e-6, 100 iterations) from one
start (the clipped human input) and from nine (it and every combination's mean), and prints
per-problem latency, the speed ratios and the objective gap against the nine starts' best;
and, stricter, against the nine starts' best at a tight tolerance (ftol 1e-12, 1000 iterations)
or at the default, the lower. Usage: bench/run.sh [N] [SEED] [REPEATS] (makes the venv).
"""
import json
import math
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import problems  # noqa: E402

BIN = sys.argv[1]
N = int(sys.argv[2]) if len(sys.argv) > 2 else 500
SEED = int(sys.argv[3]) if len(sys.argv) > 3 else 1
# Every timing is the median of this many repetitions (this machine's speed drifts by tens of
# percent between runs); every repetition of telestudy must give identical plans.
REPEATS = int(sys.argv[4]) if len(sys.argv) > 4 else 3
HAND = "mico3"

model = json.loads(subprocess.run([BIN, "model", "show", "--hand", HAND, "--format", "json"], check=True, capture_output=True, text=True).stdout)
lower, upper = np.array(model["lower"]), np.array(model["upper"])
c_mimic = np.array(model["mimic_coefficients"])
obj_pos = np.array(model["scene"]["object"])


def prep(components):
    out = []
    for c in components:
        mean, cov = np.array(c["mean"]), np.array(c["cov"])
        sign, logdet = np.linalg.slogdet(cov)
        prec = np.linalg.inv(cov)
        out.append((mean, prec, math.log(c["prior"]) - 0.5 * (len(mean) * math.log(2 * math.pi) + logdet)))
    return out


ROBOT = prep(model["components"])
HUMAN = prep(model["human_components"])


def posterior(comps, x):
    l = np.array([w - 0.5 * (x - m) @ p @ (x - m) for (m, p, w) in comps])
    l -= l.max()
    e = np.exp(l)
    return e / e.sum()


def posterior_jac(comps, x):
    p = posterior(comps, x)
    g = np.array([-(pr @ (x - m)) for (m, pr, _) in comps])
    gbar = p @ g
    return p, p[:, None] * (g - gbar)


def descriptor(w):
    return np.array([np.prod([w[j] if k & (1 << j) else 1 - w[j] for j in range(3)]) for k in range(8)])


def rotvec(q):
    q = np.array(q) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    n = np.linalg.norm(q[1:])
    if n < 1e-12:
        return 2 * q[1:]
    return q[1:] / n * 2 * math.atan2(n, q[0])


def features(hand, robot_hand):
    pos = np.array(hand["position"]) - obj_pos
    f = hand["fingers"]
    fingers = f if robot_hand == "human" else [f[0], 0.5 * (f[1] + f[2]), 0.5 * (f[3] + f[4])]
    return np.concatenate([pos, rotvec(hand["orientation"]), fingers])


def make(ph, h, c):
    def f(r):
        p = posterior(ROBOT, r)
        return 0.5 * np.sum((p - ph) ** 2) + np.sum(c * (r - h) ** 2)

    def grad(r):
        p, j = posterior_jac(ROBOT, r)
        return j.T @ (p - ph) + 2 * c * (r - h)

    return f, grad


def slsqp(f, grad, starts, tight=False):
    """SLSQP (analytic gradient, the bounds of eq. 5) from every start; the lowest objective.
    SciPy's defaults unless `tight`."""
    bounds = list(zip(lower, upper))
    options = {"maxiter": 1000, "ftol": 1e-12} if tight else {}
    return min(f(minimize(f, s, jac=grad, method="SLSQP", bounds=bounds, options=options).x) for s in starts)


def timed(fn):
    """The median wall time of REPEATS calls (µs) and the last call's value."""
    ts, v = [], None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        v = fn()
        ts.append((time.perf_counter() - t0) * 1e6)
    return float(np.median(ts)), v


def main():
    probs = problems.mix(N, SEED)
    kinds = [problems.KINDS[i % len(problems.KINDS)] for i in range(N)]
    inp = "".join(json.dumps(p) + "\n" for p in probs)
    runs = []
    for _ in range(REPEATS):
        out = subprocess.run([BIN, "plan", "--hand", HAND], input=inp, check=True, capture_output=True, text=True).stdout
        runs.append([json.loads(l) for l in out.splitlines()])
    ours = runs[0]
    assert len(ours) == N and all("robot" in o for o in ours), "every problem planned"
    strip = lambda o: {k: v for k, v in o.items() if k != "solve_us"}
    assert all(list(map(strip, r)) == list(map(strip, ours)) for r in runs), "plans are deterministic"
    for i, o in enumerate(ours):
        o["solve_us"] = float(np.median([r[i]["solve_us"] for r in runs]))
    checks = {"p_human": 0.0, "p_robot": 0.0, "objective": 0.0, "intent": 0.0, "bounds": 0, "mimic_not_clipped_hand": 0}
    rows = []
    for i, (p, o) in enumerate(zip(probs, ours)):
        h = features(p["hand"], HAND)
        assert np.allclose(h, o["human_features"], atol=1e-9), (h, o["human_features"])
        r = np.array(o["robot"])
        checks["bounds"] += int(np.any(r < lower - 1e-12) or np.any(r > upper + 1e-12))
        if p["controller"] == "mimic":
            checks["mimic_not_clipped_hand"] += int(not np.allclose(r, np.clip(h, lower, upper), atol=1e-12))
            continue
        w = p.get("intent")
        if w is None:
            hh = features(p["hand"], "human")
            post = posterior(HUMAN, hh)
            w = [sum(post[k] for k in range(8) if k & (1 << j)) for j in range(3)]
            checks["intent"] = max(checks["intent"], float(np.max(np.abs(np.array(w) - o["intent"]))))
        ph = descriptor(np.array(w))
        c = c_mimic * p.get("gain", 1.0) if p["controller"] == "knitro" else np.zeros_like(c_mimic)
        f, grad = make(ph, h, c)
        checks["p_human"] = max(checks["p_human"], float(np.max(np.abs(ph - o["p_human"]))))
        checks["p_robot"] = max(checks["p_robot"], float(np.max(np.abs(posterior(ROBOT, r) - o["p_robot"]))))
        checks["objective"] = max(checks["objective"], abs(f(r) - o["objective"]))
        # One start: the clipped human input. Nine: it and every combination's mean.
        one = [np.clip(h, lower, upper)]
        nine = one + [np.clip(m, lower, upper) for (m, _, _) in ROBOT]
        t_one, _ = timed(lambda: slsqp(f, grad, one))
        t_nine, best9 = timed(lambda: slsqp(f, grad, nine))
        # The stricter reference: the 9-start at a tight tolerance or at the default, the lower.
        strict = min(best9, slsqp(f, grad, nine, tight=True))
        rows.append({"i": i, "kind": kinds[i], "controller": p["controller"], "ours_us": o["solve_us"], "one_us": t_one, "nine_us": t_nine,
                     "gap": o["objective"] - best9, "gap_strict": o["objective"] - strict, "objective": o["objective"], "best": best9, "strict": strict, "problem": p})
    q = lambda v, x: float(np.percentile(v, x)) if len(v) else float("nan")
    print(f"{N} problems (seed {SEED}, hand {HAND}, timings the median of {REPEATS} runs, per problem, start-up excluded); independent checks, max abs differences:")
    print(f"  p_human {checks['p_human']:.2e}  p_robot {checks['p_robot']:.2e}  objective {checks['objective']:.2e}  inferred intent {checks['intent']:.2e}  out of bounds: {checks['bounds']}  mimic not the clipped hand: {checks['mimic_not_clipped_hand']} of {sum(p['controller'] == 'mimic' for p in probs)}")
    groups = [("all", lambda r: True)] + [(c, lambda r, c=c: r["controller"] == c) for c in ["knitro", "intent"]] + [(k, lambda r, k=k: r["kind"] == k) for k in ["realistic", "box", "far", "degenerate"]]
    for name, sel in groups:
        g = [r for r in rows if sel(r)]
        if not g:
            continue
        ours_t, one_t, nine_t = (np.array([r[k] for r in g]) for k in ["ours_us", "one_us", "nine_us"])
        gaps = np.array([r["gap"] for r in g])
        strict = np.array([r["gap_strict"] for r in g])
        r1, r9 = one_t / np.maximum(ours_t, 1), nine_t / np.maximum(ours_t, 1)
        print(f"  {name} ({len(g)} problems):")
        print(f"    telestudy        p50 {q(ours_t,50):8.0f} us  p99 {q(ours_t,99):8.0f} us  max {ours_t.max():8.0f} us")
        print(f"    SLSQP, 1 start   p50 {q(one_t,50):8.0f} us  p99 {q(one_t,99):8.0f} us   per problem ÷ ours: median {np.median(r1):6.1f}x, min {r1.min():6.2f}x, >= 3x on {np.mean(r1 >= 3)*100:5.1f} %")
        print(f"    SLSQP, 9 starts  p50 {q(nine_t,50):8.0f} us  p99 {q(nine_t,99):8.0f} us   per problem ÷ ours: median {np.median(r9):6.1f}x, min {r9.min():6.2f}x, >= 100x on {np.mean(r9 >= 100)*100:5.1f} %")
        print(f"    objective <= 9-start best + 1e-6 on {np.mean(gaps <= 1e-6)*100:.1f} %, worse by > 0.01 on {int(np.sum(gaps > 0.01))}, worst gap {gaps.max():.2e}, best gain {-gaps.min():.2e}")
        print(f"    stricter (9-start at ftol 1e-12, 1000 iterations): <= + 1e-6 on {np.mean(strict <= 1e-6)*100:.1f} %, worse by > 0.01 on {int(np.sum(strict > 0.01))}")
    dump = __import__("os").environ.get("BENCH_DUMP", __file__.rsplit("/", 1)[0] + "/last-run.jsonl")
    if dump:
        with open(dump, "w") as fh:
            for r in rows:
                fh.write(json.dumps(r) + "\n")
    print(f"  per-problem objectives, gaps and times: {dump}")
    worst = sorted(rows, key=lambda r: -r["gap"])[:5]
    print("  worst gaps:", [(r["i"], r["kind"], r["controller"], float(r["gap"])) for r in worst])


if __name__ == "__main__":
    main()
