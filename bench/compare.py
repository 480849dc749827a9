"""Side-by-side: telestudy's KNITRO/Intent solver against SciPy on the same problems.

Rebuilds the objective independently from `telestudy model show` (so it also checks that the
reported p_human, p_robot and objective are what the model says), solves every problem with
SciPy's SLSQP (analytic gradient) and least_squares (trf, bounds) from the issue's starts
(clipped human input, means of the two most likely combinations), and prints latency, the
speed ratio and the objective gap. Usage: bench/run.sh [N] [SEED] (makes the venv).
"""
import json
import math
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import least_squares, minimize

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

    def res(r):
        return np.concatenate([posterior(ROBOT, r) - ph, np.sqrt(2 * c) * (r - h)])

    def res_jac(r):
        _, j = posterior_jac(ROBOT, r)
        return np.vstack([j, np.diag(np.sqrt(2 * c))])

    return f, grad, res, res_jac


def main():
    import random
    rng = random.Random(SEED)
    kinds = ["realistic"] * 6 + ["far"] * 2 + ["degenerate"] * 2
    probs = [problems.problem(rng, kinds[i % len(kinds)]) for i in range(N)]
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
    checks = {"p_human": 0.0, "p_robot": 0.0, "objective": 0.0, "intent": 0.0, "bounds": 0}
    bounds = list(zip(lower, upper))
    gaps, ratio, t_ours, t_slsqp, t_lsq, gaps_lsq = [], [], [], [], [], []
    for p, o in zip(probs, ours):
        h = features(p["hand"], HAND)
        assert np.allclose(h, o["human_features"], atol=1e-9), (h, o["human_features"])
        w = p.get("intent")
        if w is None:
            hh = features(p["hand"], "human")
            post = posterior(HUMAN, hh)
            w = [sum(post[k] for k in range(8) if k & (1 << j)) for j in range(3)]
            checks["intent"] = max(checks["intent"], float(np.max(np.abs(np.array(w) - o["intent"]))))
        ph = descriptor(np.array(w))
        c = c_mimic * p.get("gain", 1.0) if p["controller"] == "knitro" else np.zeros_like(c_mimic)
        r = np.array(o["robot"])
        f, grad, res, res_jac = make(ph, h, c)
        checks["p_human"] = max(checks["p_human"], float(np.max(np.abs(ph - o["p_human"]))))
        checks["p_robot"] = max(checks["p_robot"], float(np.max(np.abs(posterior(ROBOT, r) - o["p_robot"]))))
        checks["objective"] = max(checks["objective"], abs(f(r) - o["objective"]))
        checks["bounds"] += int(np.any(r < lower - 1e-12) or np.any(r > upper + 1e-12))
        order = sorted(range(8), key=lambda k: (-ph[k], k))
        starts = [np.clip(h, lower, upper)] + [np.clip(ROBOT[k][0], lower, upper) for k in order[:2]]
        ts, tl = [], []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            best = min(f(minimize(f, s, jac=grad, method="SLSQP", bounds=bounds, options={"maxiter": 200, "ftol": 1e-12}).x) for s in starts)
            t1 = time.perf_counter()
            best_lsq = min(f(least_squares(res, s, jac=res_jac, bounds=(lower, upper), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12).x) for s in starts)
            t2 = time.perf_counter()
            ts.append((t1 - t0) * 1e6)
            tl.append((t2 - t1) * 1e6)
        t_ours.append(o["solve_us"])
        t_slsqp.append(float(np.median(ts)))
        t_lsq.append(float(np.median(tl)))
        gaps.append(o["objective"] - best)
        gaps_lsq.append(o["objective"] - best_lsq)
    q = lambda v, x: float(np.percentile(v, x))
    print(f"{N} problems (seed {SEED}, hand {HAND}, timings the median of {REPEATS} runs); independent checks, max abs differences:")
    print(f"  p_human {checks['p_human']:.2e}  p_robot {checks['p_robot']:.2e}  objective {checks['objective']:.2e}  inferred intent {checks['intent']:.2e}  out of bounds: {checks['bounds']}")
    g, g2 = np.array(gaps), np.array(gaps_lsq)
    t_ours, t_slsqp, t_lsq = np.array(t_ours), np.array(t_slsqp), np.array(t_lsq)
    for ctl in ["knitro", "intent"]:
        m = np.array([p["controller"] == ctl for p in probs])
        print(f"  {ctl} ({m.sum()} problems):")
        print(f"    telestudy      p50 {q(t_ours[m],50):8.0f} us  p99 {q(t_ours[m],99):8.0f} us")
        print(f"    SciPy SLSQP    p50 {q(t_slsqp[m],50):8.0f} us  p99 {q(t_slsqp[m],99):8.0f} us  (3 starts)")
        print(f"    SciPy lsq trf  p50 {q(t_lsq[m],50):8.0f} us  p99 {q(t_lsq[m],99):8.0f} us  (3 starts)")
        print(f"    speed ratio SLSQP/telestudy: median per problem {np.median(t_slsqp[m]/np.maximum(t_ours[m],1)):.1f}x, total {t_slsqp[m].sum()/max(t_ours[m].sum(),1):.1f}x")
        print(f"    objective within 1e-6 of SLSQP's best: {np.mean(g[m] <= 1e-6)*100:.1f}%, of lsq's best: {np.mean(g2[m] <= 1e-6)*100:.1f}%, of both: {np.mean(np.maximum(g[m], g2[m]) <= 1e-6)*100:.1f}%  (worst gap {max(g[m].max(), g2[m].max()):.2e})")
    dump = __import__("os").environ.get("BENCH_DUMP", __file__.rsplit("/", 1)[0] + "/last-run.jsonl")
    if dump:
        with open(dump, "w") as fh:
            for i, (p, o) in enumerate(zip(probs, ours)):
                fh.write(json.dumps({"i": i, "problem": p, "ours": o, "gap_slsqp": float(g[i]), "gap_lsq": float(g2[i]), "t_slsqp_us": float(t_slsqp[i])}) + "\n")
    print(f"  per-problem objectives, gaps and times: {dump}")
    worst = np.argsort(-np.maximum(g, g2))[:5]
    print("  worst gaps against either:", [(int(i), float(max(g[i], g2[i])), probs[i]["controller"]) for i in worst])


if __name__ == "__main__":
    main()
