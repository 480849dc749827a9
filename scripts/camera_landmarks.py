#!/usr/bin/env python3
"""Camera -> MediaPipe Hands -> JSON lines for `telestudy node tracker --source landmarks`.

    python3 -m venv .venv-camera && .venv-camera/bin/pip install mediapipe opencv-python
    .venv-camera/bin/python scripts/camera_landmarks.py --camera 0 --calibration cam.json \
        | telestudy node tracker --source landmarks --lcm-url 'udpm://239.255.76.67:7667?ttl=1'

Not needed by any test. MediaPipe's world landmarks are metric and centred on the hand; the
calibration file puts them in the table frame: {"rotation": 3x3 camera->table, "palm": [x, y, z]}
where "palm" is the table-frame palm position to use when no depth source is wired in (a lab
with a depth camera replaces `palm_position()` below with the deprojected palm pixel). All the
geometry (orientation, closures) is done by telestudy, in Rust, from these landmarks.
"""
import argparse
import json
import sys
import time

import cv2
import mediapipe as mp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--camera", type=int, default=0)
    ap.add_argument("--calibration", required=True)
    args = ap.parse_args()
    cal = json.load(open(args.calibration))
    rot, palm = cal["rotation"], cal["palm"]

    def to_table(p):
        return [sum(rot[i][j] * p[j] for j in range(3)) for i in range(3)]

    def palm_position(world):
        return palm

    cap = cv2.VideoCapture(args.camera)
    with mp.solutions.hands.Hands(max_num_hands=1, model_complexity=1) as hands:
        while cap.isOpened():
            ok, image = cap.read()
            if not ok:
                break
            utime = int(time.time() * 1e6)
            result = hands.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
            if not result.multi_hand_world_landmarks:
                print(json.dumps({"utime": utime, "landmarks": None}), flush=True)
                continue
            world = result.multi_hand_world_landmarks[0].landmark
            side = result.multi_handedness[0].classification[0]
            centre = palm_position(world)
            points = [[c + v for c, v in zip(centre, to_table([l.x, l.y, l.z]))] for l in world]
            print(json.dumps({"utime": utime, "handedness": side.label, "score": side.score,
                              "landmarks": points, "palm_position": centre}), flush=True)


if __name__ == "__main__":
    sys.exit(main())
