"""Seeded planning problems for `telestudy plan`: realistic hands near the cup, and adversarial
ones (far outside the bounds, ambiguous intent, degenerate closures). JSON lines on stdout."""
import json
import math
import random
import sys

CUP = (0.0, 0.45, 0.0)


def quat(rx, ry, rz):
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        return [1.0, 0.0, 0.0, 0.0]
    s = math.sin(a / 2) / a
    return [math.cos(a / 2), rx * s, ry * s, rz * s]


def problem(rng, kind):
    if kind == "realistic":
        pos = [CUP[0] + rng.gauss(-0.06, 0.03), CUP[1] + rng.gauss(0.0, 0.03), CUP[2] + rng.gauss(0.08, 0.03)]
        ori = quat(rng.gauss(0.1, 0.2), rng.gauss(1.3, 0.3), rng.gauss(0.0, 0.2))
        fingers = [min(1.0, max(0.0, rng.gauss(0.75, 0.15))) for _ in range(5)]
    elif kind == "far":
        pos = [rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-2, 2)]
        ori = quat(*(rng.uniform(-3, 3) for _ in range(3)))
        fingers = [rng.random() for _ in range(5)]
    else:  # degenerate closures, odd orientations
        pos = [CUP[0] + rng.uniform(-0.3, 0.3), CUP[1] + rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.5)]
        ori = quat(*(rng.uniform(-3.1, 3.1) for _ in range(3)))
        fingers = [rng.choice([0.0, 1.0]) for _ in range(5)]
    p = {"controller": rng.choice(["knitro", "knitro", "intent"]), "hand": {"position": pos, "orientation": ori, "fingers": fingers}}
    r = rng.random()
    if r < 0.3:
        p["intent"] = [rng.random() for _ in range(3)]
    elif r < 0.45:
        p["intent"] = [0.5, 0.5, 0.5]  # ambiguous
    elif r < 0.5:
        p["intent"] = [rng.choice([0.0, 1.0]) for _ in range(3)]
    return p


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    rng = random.Random(seed)
    kinds = ["realistic"] * 6 + ["far"] * 2 + ["degenerate"] * 2
    for i in range(n):
        print(json.dumps(problem(rng, kinds[i % len(kinds)])))


if __name__ == "__main__":
    main()
