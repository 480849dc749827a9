"""SIGTERM in the middle of `telestudy export --csv`, without a race.

The export's stdout is a pipe filled to the brim before it starts, so its first progress line
(written after the views, before the directory takes its name) blocks until this script reads.
The script waits for the export's "writing into" line on stderr (its signal handlers are in
place by then), sends SIGTERM, and only then drains stdout: whatever the export was doing, the
signal is in before it can rename anything.

argv: telestudy, database, export directory. Prints one JSON object: exit code, stdout, stderr.
"""
import fcntl
import json
import os
import signal
import subprocess
import sys

F_SETPIPE_SZ, F_GETPIPE_SZ = 1031, 1032

telestudy, db, out = sys.argv[1:4]
r, w = os.pipe()
fcntl.fcntl(w, F_SETPIPE_SZ, 4096)
size = fcntl.fcntl(w, F_GETPIPE_SZ)
os.set_blocking(w, False)
filled = 0
try:
    while True:
        filled += os.write(w, b"#" * size)
except BlockingIOError:
    pass
os.set_blocking(w, True)
p = subprocess.Popen(
    [telestudy, "export", "--db", db, "--csv", out],
    stdin=subprocess.DEVNULL,
    stdout=w,
    stderr=subprocess.PIPE,
)
os.close(w)
first = p.stderr.readline()
p.send_signal(signal.SIGTERM)
data = b""
while chunk := os.read(r, 65536):
    data += chunk
rest = p.stderr.read()
rc = p.wait()
print(json.dumps({
    "code": rc,
    "filled": filled,
    "stdout": data[filled:].decode(),
    "stderr": (first + rest).decode(),
}))
