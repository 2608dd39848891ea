#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz harnesses (tests/fuzz/corpus/): small valid inputs of
each format, so that fuzzing starts from what parses. Protobuf seeds are encoded by hand (wire
format: varint keys, length-delimited messages, fixed64 doubles, fixed32 floats)."""
import os
import struct
import subprocess
import tempfile

here = os.path.dirname(os.path.abspath(__file__))


def write(harness, name, data):
    path = os.path.join(here, "corpus", harness, name)
    with open(path, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def varint(v):
    out = b""
    while True:
        b = v & 0x7F
        v >>= 7
        out += bytes([b | (0x80 if v else 0)])
        if not v:
            return out


def key(field, wire):
    return varint(field << 3 | wire)


def vint(field, v):
    return key(field, 0) + varint(v)


def blob(field, data):
    return key(field, 2) + varint(len(data)) + data


def dbl(field, v):
    return key(field, 1) + struct.pack("<d", v)


def flt(field, v):
    return key(field, 5) + struct.pack("<f", v)


def pose(x, y, z, qw=1.0):
    return dbl(1, x) + dbl(2, y) + dbl(3, z) + dbl(7, qw)


# g2o: 2D and 3D vertices and edges, a FIX line, a comment.
write("g2o_reader_fuzz", "se2.g2o",
      "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\nEDGE_SE2 0 1 1 0 0.1 500 0 0 500 0 5000\nFIX 0\n")
write("g2o_reader_fuzz", "se3.g2o",
      "# sphere\nVERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n"
      "EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 " + " ".join(
          "100" if i == j else "0" for i in range(6) for j in range(i, 6)) + "\n")
write("g2o_reader_fuzz", "edges_only.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n")

# CARMEN, TUM, relations.
write("carmen_reader_fuzz", "log.clf",
      "# CARMEN log\nODOM 0 0 0 0 0 0 1.0 host 1.0\n"
      "FLASER 5 1.0 1.1 1.2 1.3 1.4 0 0 0 0 0 0 1.5 host 1.5\n"
      "ROBOTLASER1 0 -1.57 3.14 0.01 81.9 0.1 0 3 1.0 2.0 3.0 0 0.1 0.2 0.3 0.1 0.2 0.3 0 0 0 0 0 2.0 host 2.0\n")
write("carmen_reader_fuzz", "trajectory.tum", "0.0 0 0 0 0 0 0 1\n0.1 0.1 0 0 0 0 0 1\n")
write("carmen_reader_fuzz", "relations.txt", "1.0 2.0 0.5 0.0 0 0 0 0.1\n")

# Scans: packed xyz points, with intensity and times, a laser reading, and zstd points.
points = struct.pack("<9f", 1, 2, 3, 4, 5, 6, 7, 8, 9)
names = blob(1, b"lab") + blob(2, b"robot") + vint(3, 7) + vint(4, 1000)
write("scan_decode_fuzz", "points.bin", names + blob(5, blob(1, points) + vint(2, 3)))
with_time = struct.pack("<10f", 1, 2, 3, 0.5, 0.1, 4, 5, 6, 0.5, 0.2)
write("scan_decode_fuzz", "points_time.bin", names + blob(5, blob(1, with_time) + vint(2, 2) + vint(3, 1) + vint(5, 1)))
ranges = b"".join(struct.pack("<f", r) for r in (1.0, 2.0, 3.0, 0.0))
write("scan_decode_fuzz", "laser.bin", names + blob(6, flt(1, -1.5) + flt(2, 0.01) + flt(3, 0.1) + flt(4, 30.0) + blob(5, ranges)))
with tempfile.TemporaryDirectory() as tmp:
    raw = os.path.join(tmp, "points")
    with open(raw, "wb") as f:
        f.write(points)
    subprocess.run(["zstd", "-q", "-f", raw, "-o", raw + ".zst"], check=True)
    with open(raw + ".zst", "rb") as f:
        compressed = f.read()
write("scan_decode_fuzz", "points_zstd.bin", names + blob(5, blob(1, compressed) + vint(2, 3) + vint(4, 1)))

# Write requests (AddNodesRequest with an odometry edge) and an access policy.
information = blob(1, b"".join(struct.pack("<d", 100.0 if i % 7 == 0 else 0.0) for i in range(36)))
node = lambda i, x: blob(2, vint(1, i) + blob(2, b"robot") + vint(3, i) + blob(4, pose(x, 0, 0)))
edge = blob(3, vint(1, 1) + vint(2, 0) + vint(3, 1) + vint(4, 1) + blob(5, pose(1, 0, 0)) + blob(6, information))
write("request_validation_fuzz", "nodes_edge.bin", blob(1, b"lab") + node(0, 0.0) + node(1, 1.0) + edge)
write("request_validation_fuzz", "policy.json",
      '{"tokens": [{"identity": "robot", "token": "0123456789abcdef"}],'
      ' "grants": [{"identity": "robot", "maps": "m*", "role": "write"}]}')

# Bags: an MCAP file (a chunk of CDR messages and one message outside chunks, a summary with
# statistics) and CDR messages alone, the type chosen by the first byte.
def cdr_header(stamp_s, frame):
    b = struct.pack("<iI", stamp_s, 0)
    return b + cdr_string(frame, len(b))


def cdr_string(s, at):
    b = s.encode() + b"\0"
    return struct.pack("<I", len(b)) + b


def pad(data, n):  # aligns what follows to n, counted after the 4-byte encapsulation
    return data + b"\0" * ((n - len(data) % n) % n)


def cdr_odometry():
    body = cdr_header(10, "odom")
    body += cdr_string("base_link", len(body))
    body = pad(body, 8) + struct.pack("<7d", 1, 2, 0, 0, 0, 0, 1) + struct.pack("<78d", *([0.0] * 78))
    return b"\0\1\0\0" + body


def cdr_laser():
    body = cdr_header(10, "laser")
    body = pad(body, 4) + struct.pack("<7f", -1.5, 1.5, 0.5, 0, 0, 0.1, 30)
    body += struct.pack("<I4f", 4, 1, 2, 3, 4) + struct.pack("<I", 0)
    return b"\0\1\0\0" + body


def cdr_tf():
    body = struct.pack("<I", 1) + cdr_header(10, "base_link")
    body += cdr_string("laser", len(body))
    body = pad(body, 8) + struct.pack("<7d", 0.1, 0, 0.2, 0, 0, 0, 1)
    return b"\0\1\0\0" + body


def mcap_string(s):
    return struct.pack("<I", len(s)) + s.encode()


def mcap_record(opcode, body):
    return bytes([opcode]) + struct.pack("<Q", len(body)) + body


messages = [(1, "/odom", "nav_msgs/msg/Odometry", cdr_odometry()),
            (2, "/scan", "sensor_msgs/msg/LaserScan", cdr_laser()),
            (3, "/tf_static", "tf2_msgs/msg/TFMessage", cdr_tf())]
definitions = b""
for cid, topic, kind, _ in messages:
    definitions += mcap_record(0x03, struct.pack("<H", cid) + mcap_string(kind) + mcap_string("ros2msg") + mcap_string(""))
    definitions += mcap_record(0x04, struct.pack("<HH", cid, cid) + mcap_string(topic) + mcap_string("cdr") + struct.pack("<I", 0))
inner = definitions
for cid, _, _, data in messages[:2]:
    inner += mcap_record(0x05, struct.pack("<HIQQ", cid, 0, 10**10, 10**10) + data)
chunk = struct.pack("<QQQI", 0, 0, len(inner), 0) + mcap_string("") + struct.pack("<Q", len(inner)) + inner
mcap = b"\x89MCAP0\r\n" + mcap_record(0x01, mcap_string("ros2") + mcap_string("seed")) + mcap_record(0x06, chunk)
mcap += mcap_record(0x05, struct.pack("<HIQQ", 3, 0, 10**10, 10**10) + messages[2][3])
mcap += mcap_record(0x0F, struct.pack("<I", 0)) + definitions
counts = b"".join(struct.pack("<HQ", cid, 1) for cid, _, _, _ in messages)
mcap += mcap_record(0x0B, struct.pack("<QHIIIIQQ", 3, 3, 3, 0, 0, 1, 0, 0) + struct.pack("<I", len(counts)) + counts)
mcap += mcap_record(0x02, struct.pack("<QQI", 0, 0, 0)) + b"\x89MCAP0\r\n"
write("bag_reader_fuzz", "seed.mcap", mcap)
for number, (_, _, kind, data) in enumerate(messages):
    write("bag_reader_fuzz", kind.split("/")[-1] + ".cdr", bytes([number]) + data)
