"""Seeded planning problems for `telestudy plan`: realistic hands near the cup, hands anywhere
in the workspace box with orientations uniform on SO(3), and adversarial ones (far outside the
bounds, ambiguous intent, degenerate closures); every controller; intents inferred, random,
ambiguous and one-hot. JSON lines on stdout."""
import json
import math
import random
import sys

CUP = (0.0, 0.45, 0.0)
# The bounds of eq. 5 on the position features (hand position - cup), as `model show` gives them.
BOX_LO = (-0.25, -0.25, 0.02)
BOX_HI = (0.25, 0.25, 0.4)


def quat(rx, ry, rz):
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        return [1.0, 0.0, 0.0, 0.0]
    s = math.sin(a / 2) / a
    return [math.cos(a / 2), rx * s, ry * s, rz * s]


def uniform_quaternion(rng):
    """Shoemake's method: uniform on SO(3). [w, x, y, z]."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    return [b * math.cos(2 * math.pi * u3), a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2), b * math.sin(2 * math.pi * u3)]


def problem(rng, kind):
    if kind == "box":
        pos = [CUP[i] + rng.uniform(BOX_LO[i], BOX_HI[i]) for i in range(3)]
        ori = uniform_quaternion(rng)
        fingers = [rng.random() for _ in range(5)]
    elif kind == "realistic":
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
    p = {"controller": rng.choice(["knitro", "knitro", "intent", "intent", "mimic"]), "hand": {"position": pos, "orientation": ori, "fingers": fingers}}
    r = rng.random()
    if r < 0.3:
        p["intent"] = [rng.random() for _ in range(3)]
    elif r < 0.45:
        p["intent"] = [0.5, 0.5, 0.5]  # ambiguous
    elif r < 0.6:
        p["intent"] = [rng.choice([0.0, 1.0]) for _ in range(3)]
    # else: inferred from the hand by the human model
    return p


KINDS = ["realistic"] * 3 + ["box"] * 4 + ["far"] + ["degenerate"] * 2


def mix(n, seed):
    rng = random.Random(seed)
    return [problem(rng, KINDS[i % len(KINDS)]) for i in range(n)]


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    for p in mix(n, seed):
        print(json.dumps(p))


if __name__ == "__main__":
    main()
