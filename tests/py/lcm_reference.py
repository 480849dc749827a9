"""Drives lcm-gen's generated Python types for telestudy's conformance tests.

Usage (PYTHONPATH must contain the lcm-gen -p output):
  lcm_reference.py fingerprints NAME...        -> "NAME HEX" per type
  lcm_reference.py reencode < "NAME HEX" lines -> "NAME HEX" (decoded, then encoded again)
  lcm_reference.py random TABLE.json SEED N    -> N random values per type, "NAME HEX"
  lcm_reference.py hand_pose                    -> one telestudy.hand_pose_t with known values
The type table gives, per type, [member, kind, dims] with kind a primitive name or
"struct:FULL.NAME" and dims a list of ints (fixed) or member names (variable).
"""
import importlib
import json
import random
import struct
import sys


def cls(full):
    pkg, _, short = full.rpartition(".")
    return getattr(importlib.import_module(pkg), short)


def fingerprints(names):
    for n in names:
        print(n, cls(n)._get_packed_fingerprint().hex())


def materialise(value):
    """lcm-gen 1.3.1's Python backend decodes boolean arrays as map(bool, ...), a one-shot
    iterator on Python 3 that its own encoder cannot index. Turn those into lists (recursively);
    every byte it encodes is still the generated code's."""
    if isinstance(value, map):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [materialise(v) for v in value]
    if hasattr(value, "__slots__"):
        for slot in value.__slots__:
            setattr(value, slot, materialise(getattr(value, slot)))
    return value


def reencode():
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        name, hexdata = line.split(" ", 1)
        try:
            value = materialise(cls(name).decode(bytes.fromhex(hexdata)))
            print(name, value.encode().hex())
        except Exception as e:  # report, do not stop: the Rust side counts mismatches
            print(name, "ERR", repr(e))


ALPHABET = "aZ0 _/é→😀\n\""
INT_RANGES = {
    "int8_t": (-128, 127),
    "int16_t": (-(2**15), 2**15 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def scalar(rng, kind, table, depth):
    if kind in INT_RANGES:
        lo, hi = INT_RANGES[kind]
        return rng.choice([lo, hi, 0, -1, rng.randint(lo, hi)])
    if kind == "byte":
        return rng.randint(0, 255)
    if kind == "boolean":
        return rng.random() < 0.5
    if kind == "double":
        return rng.choice([0.0, -0.0, 1e308, -5e-324, float("inf"), rng.uniform(-1e6, 1e6)])
    if kind == "float":
        x = rng.choice([0.0, -1.5, 3.4e38, float("-inf"), rng.uniform(-1e3, 1e3)])
        return struct.unpack(">f", struct.pack(">f", x))[0]
    if kind == "string":
        return "".join(rng.choice(ALPHABET) for _ in range(rng.randint(0, 8)))
    assert kind.startswith("struct:"), kind
    return make(rng, kind[len("struct:"):], table, depth - 1)


def array(rng, obj, kind, dims, table, depth):
    if not dims:
        return scalar(rng, kind, table, depth)
    n = dims[0] if isinstance(dims[0], int) else getattr(obj, dims[0])
    if kind == "byte" and len(dims) == 1:
        return bytes(rng.randint(0, 255) for _ in range(n))
    return [array(rng, obj, kind, dims[1:], table, depth) for _ in range(n)]


def make(rng, name, table, depth):
    members = table[name]
    lengths = {d for (_, _, dims) in members for d in dims if isinstance(d, str)}
    obj = cls(name)()
    for member, kind, dims in members:
        if member in lengths:
            value = rng.randint(0, 3) if depth > 0 else 0
        else:
            value = array(rng, obj, kind, dims, table, depth)
        setattr(obj, member, value)
    return obj


def random_values(table_path, seed, count):
    table = json.load(open(table_path))
    rng = random.Random(seed)
    for name in table:
        for _ in range(count):
            print(name, make(rng, name, table, 3).encode().hex())


def hand_pose():
    m = cls("telestudy.hand_pose_t")()
    m.utime = 1700000000123456
    m.seq = 42
    m.tracking = True
    m.confidence = 0.75
    m.position = [0.1, -0.2, 0.3]
    m.orientation = [1.0, 0.0, 0.0, 0.0]
    m.fingers = [0.0, 0.25, 0.5, 0.75, 1.0]
    print(m.encode().hex())


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "fingerprints":
        fingerprints(sys.argv[2:])
    elif cmd == "reencode":
        reencode()
    elif cmd == "random":
        random_values(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    elif cmd == "hand_pose":
        hand_pose()
    else:
        sys.exit("unknown command " + cmd)
