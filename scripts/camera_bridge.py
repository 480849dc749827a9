#!/usr/bin/env python3
"""telestudy's camera bridge: sensor I/O only. Every number it prints is read off the camera,
the recording or MediaPipe; all geometry (depth, deprojection, the table frame, orientation,
closures, the marker's pose) is telestudy's, in Rust. Run by `telestudy node tracker --source
camera` and `telestudy tracker ...`; its venv is made by `scripts/setup.sh camera`.

    track   --input realsense|DIR|FILE.db3|FILE.bag [--landmarks FILE.jsonl] [--frames N]
    record  --out DIR [--input realsense|FILE.db3|FILE.bag] [--frames N]   (into a folder; a
            recording is converted as fast as it reads, its frames keeping their timestamps)
    detect  --input ... --dictionary NAME --id N [--frames N]   (ArUco corners, for calibration)
    marker  --dictionary NAME --id N --pixels N --out FILE.png

Lines on stdout (JSON): one "intrinsics" line, then one line per frame (see rig/src/camera.rs).
A recorded folder: intrinsics.json, frames.csv (frame,utime), color/NNNNNN.png (8-bit),
depth/NNNNNN.png (16-bit, depth units of intrinsics.json's depth_scale, aligned to colour).
--landmarks replaces MediaPipe by recorded or synthetic landmarks (one JSON object per frame:
{"frame": n, "hand": null | {"label", "score", "pixels", "world"}}), for tests: MediaPipe's
detector needs a real hand.
"""
import argparse
import atexit
import csv
import json
import os
import sys
import time

PALM = (0, 1, 5, 9, 13, 17)  # the landmarks whose bounding box is the depth crop


def now_us():
    return time.time_ns() // 1000


def emit(obj):
    sys.stdout.write(json.dumps(obj, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def intrinsics_line(width, height, fx, fy, cx, cy, depth_scale, coeffs):
    return {"type": "intrinsics", "width": width, "height": height, "fx": fx, "fy": fy,
            "cx": cx, "cy": cy, "depth_scale": depth_scale, "coeffs": list(coeffs)}


class Pacer:
    """Sleeps so that frames come at their recorded pace (times in seconds), from the first."""

    def __init__(self):
        self.start = self.first = None

    def wait(self, recorded):
        if self.start is None:
            self.start, self.first = time.monotonic(), recorded
        delay = self.start + (recorded - self.first) - time.monotonic()
        if delay > 0:
            time.sleep(delay)


class Folder:
    """A recorded folder, frame by frame (colour BGR uint8, depth uint16)."""

    def __init__(self, path):
        import cv2
        self.cv2, self.path = cv2, path
        with open(os.path.join(path, "intrinsics.json")) as f:
            i = json.load(f)
        self.intrinsics = intrinsics_line(i["width"], i["height"], i["fx"], i["fy"], i["cx"],
                                          i["cy"], i["depth_scale"], i.get("coeffs", []))
        with open(os.path.join(path, "frames.csv")) as f:
            self.rows = [(int(r["frame"]), int(r["utime"])) for r in csv.DictReader(f)]

    def frames(self, paced=True):
        """Paced: at the recorded pace, each frame stamped when read (see Recording)."""
        pacer = Pacer()
        for n, recorded in self.rows:
            if paced:
                pacer.wait(recorded / 1e6)
            colour = self.cv2.imread(os.path.join(self.path, "color", f"{n:06d}.png"),
                                     self.cv2.IMREAD_COLOR)
            depth = self.cv2.imread(os.path.join(self.path, "depth", f"{n:06d}.png"),
                                    self.cv2.IMREAD_UNCHANGED)
            if colour is None:
                sys.exit(f"camera_bridge: {self.path}: color/{n:06d}.png is missing or not an image")
            if depth is not None and depth.dtype.name != "uint16":
                sys.exit(f"camera_bridge: {self.path}: depth/{n:06d}.png is not 16-bit")
            # A recorded frame is stamped when it is read: it is fresh to the planner.
            yield n, now_us() if paced else recorded, colour, depth


class RealSense:
    """A live camera, depth aligned to colour; its latest frames (a late frame is stale)."""

    def __init__(self, width=640, height=480, fps=30):
        import numpy as np
        import pyrealsense2 as rs
        self.np, self.rs = np, rs
        self.pipe = rs.pipeline()
        cfg = rs.config()
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.bgr8, fps)
        profile = self.pipe.start(cfg)
        self.align = rs.align(rs.stream.color)
        self.scale = profile.get_device().first_depth_sensor().get_depth_scale()
        k = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = intrinsics_line(k.width, k.height, k.fx, k.fy, k.ppx, k.ppy,
                                          self.scale, k.coeffs)

    def frames(self, paced=True):
        # A live camera is its own pace: `paced` is for recordings.
        rs, np = self.rs, self.np
        while True:
            try:
                fs = self.pipe.wait_for_frames(5000)
            except RuntimeError:
                # A live camera that stalls (a USB hiccup) is waited for; meanwhile the
                # tracker publishes that the camera is quiet.
                print("camera_bridge: no frame from the camera for 5 s", file=sys.stderr,
                      flush=True)
                continue
            fs = self.align.process(fs)
            c, d = fs.get_color_frame(), fs.get_depth_frame()
            if not c:
                continue
            if c.get_frame_timestamp_domain() == rs.timestamp_domain.global_time:
                stamp = int(c.get_timestamp() * 1000)
            else:
                stamp = now_us()
            colour = np.asanyarray(c.get_data())
            depth = np.asanyarray(d.get_data()) if d else None
            yield c.get_frame_number(), stamp, colour, depth


_END = object()  # the recording's end, after its last frame


class Recording:
    """A RealSense recording (.db3, or the Viewer's .bag): every frame, in the recorded order,
    at the recorded pace, each colour frame with the depth frame nearest it in time.

    Read through the playback device's own sensors, not a pipeline: a pipeline starts the
    playback in real time (it drops every frame the reader has not taken when the next one is
    due, so a reader that starts late loses the first ones) and keeps one frameset. Here the
    playback is not real-time from before it starts: it hands over one frame at a time and
    reads the next only when the callback has returned, so the bounded queue below holds it
    back while the reader is busy, and nothing is dropped however slow the reader is."""

    def __init__(self, path):
        import queue
        import numpy as np
        import pyrealsense2 as rs
        self.np, self.rs, self.queue = np, rs, queue
        self.ctx = rs.context()
        dev = self.ctx.load_device(path)
        self.playback = dev.as_playback()
        self.playback.set_real_time(False)
        # Paused until both streams listen: the first sensor started starts the reading, and
        # what the other stream recorded before it is started would go to nobody.
        self.playback.pause()
        chosen = {}
        for sensor in dev.query_sensors():
            for p in sensor.get_stream_profiles():
                if p.stream_type() in (rs.stream.color, rs.stream.depth):
                    chosen.setdefault(p.stream_type(), (sensor, p))
        for kind, name in ((rs.stream.color, "colour"), (rs.stream.depth, "depth")):
            if kind not in chosen:
                raise ValueError(f"{path}: the recording has no {name} stream")
        vp = chosen[rs.stream.color][1].as_video_stream_profile()
        dp = chosen[rs.stream.depth][1].as_video_stream_profile()
        if vp.format() not in (rs.format.bgr8, rs.format.rgb8):
            raise ValueError(f"{path}: colour is recorded as {vp.format()}, not bgr8 or rgb8")
        self.rgb = vp.format() == rs.format.rgb8  # (the Viewer records rgb8; OpenCV is BGR)
        # A colour frame's depth is the depth frame nearest it, within half a colour frame
        # (at 30 per second where the recording does not say its rate).
        self.tolerance_ms = 500.0 / (vp.fps() or 30)
        self.scale = dev.first_depth_sensor().get_depth_scale()
        k = vp.get_intrinsics()
        # A recording whose depth already is the colour camera's (same model, no offset
        # between them) is used as it is: aligning it again would punch holes in it.
        e, kd = dp.get_extrinsics_to(vp), dp.get_intrinsics()
        self.aligned = (list(e.rotation) == [1, 0, 0, 0, 1, 0, 0, 0, 1]
                        and list(e.translation) == [0, 0, 0]
                        and (kd.width, kd.height, kd.fx, kd.fy, kd.ppx, kd.ppy)
                        == (k.width, k.height, k.fx, k.fy, k.ppx, k.ppy))
        self.intrinsics = intrinsics_line(k.width, k.height, k.fx, k.fy, k.ppx, k.ppy,
                                          self.scale, k.coeffs)
        if not self.aligned:
            # rs.align takes a frameset: a colour and a depth frame are made into one.
            self.align = rs.align(rs.stream.color)
            self.pair = None
            self.composer = rs.processing_block(
                lambda f, src: src.frame_ready(src.allocate_composite_frame(self.pair)))
            self.composed = rs.frame_queue(1)
            self.composer.start(self.composed)
        self.frames_in = queue.Queue(maxsize=2)
        self.closing = False
        self.playback.set_status_changed_callback(self._status)
        self.sensors = []
        for sensor, _ in chosen.values():
            if sensor not in self.sensors:
                self.sensors.append(sensor)
        for sensor in self.sensors:
            sensor.open([p for s, p in chosen.values() if s == sensor])
        for sensor in self.sensors:
            sensor.start(self._put)
        # Closed before Python shuts down, however the command ends (see close).
        atexit.register(self.close)
        self.playback.resume()

    def _put(self, item):
        # On librealsense's reading thread: blocks while the reader is busy (that is what
        # holds the playback back), and gives up only once the reader has stopped reading.
        while not self.closing:
            try:
                self.frames_in.put(item, timeout=0.5)
                return
            except self.queue.Full:
                pass

    def _status(self, status):
        # Stopped comes after the last frame's callback has returned: it is queued after it.
        if status == self.rs.playback_status.stopped:
            self._put(_END)

    def frames(self, paced=True):
        """Paced (tracking): at the recorded pace, each frame stamped when it is read, so that
        it is fresh to the planner. Not paced (converting): as fast as it reads, each frame
        with its recorded timestamp."""
        rs = self.rs
        pending, depths = [], []  # colour frames not yet matched; the latest depth frames
        latest = None
        pacer = Pacer() if paced else None
        try:
            while True:
                f = self.frames_in.get()
                if f is _END:
                    break
                t = f.get_timestamp()
                latest = t if latest is None else max(latest, t)
                if f.get_profile().stream_type() == rs.stream.depth:
                    depths = depths[-2:] + [f]
                else:
                    pending.append(f)
                # The recording is in time order: a colour frame's match is known once a
                # depth frame at or after it has come, or anything beyond its tolerance.
                while pending and ((depths and depths[-1].get_timestamp()
                                    >= pending[0].get_timestamp())
                                   or latest > pending[0].get_timestamp() + self.tolerance_ms):
                    yield self._frame(pending.pop(0), depths, pacer)
            for c in pending:
                yield self._frame(c, depths, pacer)
        finally:
            self.close()

    def _frame(self, c, depths, pacer):
        np = self.np
        near = [d for d in depths
                if abs(d.get_timestamp() - c.get_timestamp()) <= self.tolerance_ms]
        d = min(near, key=lambda d: abs(d.get_timestamp() - c.get_timestamp()), default=None)
        if d is not None and not self.aligned:
            self.pair = [d, c]
            self.composer.invoke(c)
            d = self.align.process(self.composed.wait_for_frame().as_frameset()).get_depth_frame()
            self.pair = None
        if pacer:
            pacer.wait(c.get_timestamp() / 1000.0)
        # Copied out, so that librealsense has its frames back at once.
        colour = np.array(c.get_data())
        if self.rgb:
            colour = np.ascontiguousarray(colour[:, :, ::-1])
        depth = np.array(d.get_data()) if d else None
        # Paced, a frame is stamped when it is read (it is fresh to the planner); converted,
        # it keeps its recorded time (ms → µs).
        stamp = now_us() if pacer else round(c.get_timestamp() * 1000)
        return c.get_frame_number(), stamp, colour, depth

    def close(self):
        if self.closing:
            return
        self.closing = True
        while True:
            try:
                self.frames_in.get_nowait()
            except self.queue.Empty:
                break
        for sensor in self.sensors:
            try:
                sensor.stop()
            except RuntimeError:
                pass  # stopped already, at the recording's end
            sensor.close()
        self.sensors = []
        # The playback goes now, while Python runs: librealsense's threads must not call back
        # into an interpreter that is shutting down (glibc aborts the process then).
        self.playback = self.ctx = None


def open_input(spec):
    if spec == "realsense":
        return RealSense()
    # librealsense 2.59 records rosbag2 (.db3); the RealSense Viewer's older .bag too.
    if spec.endswith(".bag") or spec.endswith(".db3"):
        return Recording(spec)
    return Folder(spec)


class Landmarks:
    """MediaPipe Hands (the paper's tracker), or landmarks read from a file."""

    def __init__(self, path):
        self.table = None
        if path:
            self.table = {}
            with open(path) as f:
                for line in f:
                    if line.strip():
                        o = json.loads(line)
                        self.table[o["frame"]] = o["hand"]
        else:
            import cv2
            import mediapipe as mp
            self.cv2 = cv2
            self.hands = mp.solutions.hands.Hands(max_num_hands=1, model_complexity=1)

    def find(self, n, colour):
        if self.table is not None:
            return self.table.get(n)
        h, w = colour.shape[:2]
        r = self.hands.process(self.cv2.cvtColor(colour, self.cv2.COLOR_BGR2RGB))
        if not r.multi_hand_landmarks:
            return None
        image = r.multi_hand_landmarks[0].landmark
        world = r.multi_hand_world_landmarks[0].landmark
        side = r.multi_handedness[0].classification[0]
        # MediaPipe's image landmarks are normalised to the image size: pixels are x*w, y*h.
        return {"label": side.label, "score": side.score,
                "pixels": [[p.x * w, p.y * h] for p in image],
                "world": [[p.x, p.y, p.z] for p in world]}


def crop(depth, pixels):
    """The depth image's samples in the bounding box of the palm's landmarks."""
    if depth is None:
        return None
    h, w = depth.shape[:2]
    us = [pixels[i][0] for i in PALM]
    vs = [pixels[i][1] for i in PALM]
    x0, x1 = max(0, int(min(us))), min(w, int(max(us)) + 2)
    y0, y1 = max(0, int(min(vs))), min(h, int(max(vs)) + 2)
    if x0 >= x1 or y0 >= y1:
        return {"x0": 0, "y0": 0, "width": 0, "height": 0, "data": []}
    box = depth[y0:y1, x0:x1]
    return {"x0": x0, "y0": y0, "width": x1 - x0, "height": y1 - y0,
            "data": box.reshape(-1).tolist()}


def track(args):
    source = open_input(args.input)
    finder = Landmarks(args.landmarks)
    emit(source.intrinsics)
    for count, (n, stamp, colour, depth) in enumerate(source.frames()):
        if args.frames and count >= args.frames:
            break
        hand = finder.find(n, colour)
        emit({"type": "frame", "frame": n, "capture_utime": stamp, "hand": hand,
              "depth": crop(depth, hand["pixels"]) if hand else None})


def record(args):
    import cv2
    cam = open_input(args.input)
    os.makedirs(os.path.join(args.out, "color"))
    os.makedirs(os.path.join(args.out, "depth"))
    k = dict(cam.intrinsics)
    del k["type"]
    with open(os.path.join(args.out, "intrinsics.json"), "w") as f:
        json.dump(k, f, indent=1)
    with open(os.path.join(args.out, "frames.csv"), "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["frame", "utime"])
        # Frames keep the camera's (or the recording's) frame numbers; a recording is
        # converted as fast as it reads, with its own timestamps.
        for i, (n, stamp, colour, depth) in enumerate(cam.frames(paced=False)):
            if args.frames and i >= args.frames:
                break
            if depth is None:
                print(f"record: frame {n} has no depth: left out", file=sys.stderr, flush=True)
                continue
            cv2.imwrite(os.path.join(args.out, "color", f"{n:06d}.png"), colour)
            cv2.imwrite(os.path.join(args.out, "depth", f"{n:06d}.png"), depth)
            out.writerow([n, stamp])
            if i % 30 == 0:
                print(f"record: frame {i}", file=sys.stderr, flush=True)


def aruco(name):
    import cv2
    d = getattr(cv2.aruco, "DICT_" + name, None)
    if d is None:
        sys.exit(f"camera_bridge: no ArUco dictionary {name!r} (e.g. 4X4_50, 5X5_100)")
    return cv2.aruco.getPredefinedDictionary(d)


def detect(args):
    import cv2
    source = open_input(args.input)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco(args.dictionary), params)
    emit(source.intrinsics)
    for count, (n, _stamp, colour, depth) in enumerate(source.frames()):
        if args.frames and count >= args.frames:
            break
        grey = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
        # Detected on the image padded with white, so that a marker cut by the image's edge
        # still closes into a candidate (telestudy tells the user it is cut off); corners are
        # given back in the image's own pixels.
        pad = 40
        padded = cv2.copyMakeBorder(grey, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
        corners, ids, rejected = detector.detectMarkers(padded)

        def quad(c):
            return [[float(x) - pad, float(y) - pad] for x, y in c.reshape(4, 2)]

        found, others = [], []
        for c, i in zip(corners, [] if ids is None else ids.reshape(-1)):
            if int(i) == args.id:
                found.append(quad(c))
            else:
                others.append(int(i))
        line = {"type": "markers", "frame": n, "id": args.id, "found": found,
                "other_ids": others, "rejected": [quad(c) for c in rejected],
                # Sharpness: the variance of the Laplacian of the image at half size (low
                # when blurred; halving first keeps the sensor's noise from counting as detail).
                "sharpness": float(cv2.Laplacian(cv2.pyrDown(grey), cv2.CV_64F).var()),
                "depth": None}
        if found and depth is not None:
            pixels = found[0]
            h, w = depth.shape[:2]
            x0, x1 = max(0, int(min(p[0] for p in pixels))), min(w, int(max(p[0] for p in pixels)) + 2)
            y0, y1 = max(0, int(min(p[1] for p in pixels))), min(h, int(max(p[1] for p in pixels)) + 2)
            line["depth"] = {"x0": x0, "y0": y0, "width": x1 - x0, "height": y1 - y0,
                             "data": depth[y0:y1, x0:x1].reshape(-1).tolist()}
        emit(line)


def marker(args):
    import cv2
    image = cv2.aruco.generateImageMarker(aruco(args.dictionary), args.id, args.pixels)
    # A white margin of one module's width all round: the detector needs the quiet zone.
    margin = args.pixels // 6
    image = cv2.copyMakeBorder(image, margin, margin, margin, margin, cv2.BORDER_CONSTANT,
                               value=255)
    if not cv2.imwrite(args.out, image):
        sys.exit(f"camera_bridge: cannot write {args.out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("track")
    t.add_argument("--input", required=True)
    t.add_argument("--landmarks")
    t.add_argument("--frames", type=int)
    r = sub.add_parser("record")
    r.add_argument("--out", required=True)
    r.add_argument("--input", default="realsense")
    r.add_argument("--frames", type=int)
    d = sub.add_parser("detect")
    d.add_argument("--input", required=True)
    d.add_argument("--dictionary", default="4X4_50")
    d.add_argument("--id", type=int, default=0)
    d.add_argument("--frames", type=int, default=30)
    m = sub.add_parser("marker")
    m.add_argument("--dictionary", default="4X4_50")
    m.add_argument("--id", type=int, default=0)
    m.add_argument("--pixels", type=int, required=True)
    m.add_argument("--out", required=True)
    args = ap.parse_args()
    try:
        {"track": track, "record": record, "detect": detect, "marker": marker}[args.command](args)
    except BrokenPipeError:
        pass  # telestudy stopped reading: it is ending
    except KeyboardInterrupt:
        pass  # Ctrl-C: how a live recording ends (what was written is kept)
    except (OSError, RuntimeError, ValueError, KeyError) as e:
        sys.exit(f"camera_bridge: {args.command}: {e}")


if __name__ == "__main__":
    main()
