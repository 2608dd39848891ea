#!/usr/bin/python3
"""A planar replay's loop closures against a reference solution of the same recording: which
ones measure the reference's relative pose (right), which are far off it (wrong, look-alikes),
and which of each the replay's own optimum kept.

  loops_against_reference.py GRAPH.g2o REFERENCE.tum

GRAPH.g2o is the backend's export of a replay (node id low 40 bits = scan index); REFERENCE.tum
holds every scan's pose, row k = scan k (another replay's trajectory, e.g. a better one of the
same log: a reference, not truth). An edge to one of a node's next two nodes in id order is
odometry (as the g2o reader classifies them), any other a loop closure. A closure is right
within 0.3 m and 3 deg of the reference's relative pose, wrong beyond 1 m or 10 deg; it is kept
when the graph's own poses satisfy it within 0.3 m (the backend's robust stage did not reject
it). The relations metric is local: two maps of a log that both score well on it can still
differ by metres between places far apart along the path, and there a right closure counts as
wrong; compare replays against the same reference, not the counts of different references.
One JSON line: {"bench":"loops_against_reference","loops","right","wrong",
"right_kept","wrong_kept","odometry_off"}.
"""

import json
import math
import sys

LOW_BITS = (1 << 40) - 1


def compose(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def off_by(a, b):
    """Translation (m) and rotation (deg) between two planar poses."""
    return math.hypot(a[0] - b[0], a[1] - b[1]), abs(math.degrees(math.atan2(math.sin(a[2] - b[2]), math.cos(a[2] - b[2]))))


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    reference = []
    for line in open(argv[2]):
        if line.startswith("#") or not line.strip():
            continue
        v = line.split()
        reference.append((float(v[1]), float(v[2]), 2 * math.atan2(float(v[6]), float(v[7]))))
    nodes, edges = {}, []
    for line in open(argv[1]):
        v = line.split()
        if not v:
            continue
        if v[0] == "VERTEX_SE2":
            nodes[int(v[1]) & LOW_BITS] = tuple(map(float, v[2:5]))
        elif v[0] == "EDGE_SE2":
            edges.append((int(v[1]) & LOW_BITS, int(v[2]) & LOW_BITS, tuple(map(float, v[3:6]))))
        elif v[0].startswith("EDGE") or v[0].startswith("VERTEX"):
            print("loops_against_reference: planar graphs only (%s)" % v[0], file=sys.stderr)
            return 2
    if max(nodes) >= len(reference):
        print("loops_against_reference: the reference has %d poses, the graph a node of scan %d"
              % (len(reference), max(nodes)), file=sys.stderr)
        return 2
    rank = {node: k for k, node in enumerate(sorted(nodes))}
    counts = {"loops": 0, "right": 0, "wrong": 0, "right_kept": 0, "wrong_kept": 0, "odometry_off": 0}
    for a, b, measured in edges:
        expected = compose(inverse(reference[a]), reference[b])
        t, r = off_by(expected, measured)
        if abs(rank[b] - rank[a]) <= 2:
            counts["odometry_off"] += 1 if t > 0.3 or r > 5 else 0
            continue
        counts["loops"] += 1
        kept = off_by(compose(inverse(nodes[a]), nodes[b]), measured)[0] < 0.3
        if t < 0.3 and r < 3:
            counts["right"] += 1
            counts["right_kept"] += kept
        elif t > 1.0 or r > 10:
            counts["wrong"] += 1
            counts["wrong_kept"] += kept
    print(json.dumps({"bench": "loops_against_reference", "graph": argv[1], "reference": argv[2], **counts}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
