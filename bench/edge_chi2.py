#!/usr/bin/python3
"""Each edge's chi2 e^T Omega e at the poses a planar g2o graph holds (the backend's export:
its optimum), odometry and loop closures apart: how many loop closures the optimum cannot fit.

  edge_chi2.py GRAPH.g2o

An edge to one of a node's next two nodes in id order is odometry (as the g2o reader
classifies them), any other a loop closure. One JSON line per kind: count, median and mean
chi2, 90th percentile, and the share beyond chi2(3)'s 95 % quantile (7.81). Debian's numpy.
"""

import json
import math
import sys

import numpy as np


def se2(x, y, t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    nodes, edges = {}, []
    for line in open(argv[1]):
        p = line.split()
        if p and p[0] == "VERTEX_SE2":
            nodes[int(p[1])] = se2(*map(float, p[2:5]))
        elif p and p[0] == "EDGE_SE2":
            i = list(map(float, p[6:12]))
            info = np.array([[i[0], i[1], i[2]], [i[1], i[3], i[4]], [i[2], i[4], i[5]]])
            edges.append((int(p[1]), int(p[2]), se2(*map(float, p[3:6])), info))
    rank = {n: k for k, n in enumerate(sorted(nodes))}
    chi2 = {"odometry": [], "loop": []}
    for a, b, measured, info in edges:
        delta = np.linalg.inv(measured) @ np.linalg.inv(nodes[a]) @ nodes[b]
        e = np.array([delta[0, 2], delta[1, 2], math.atan2(delta[1, 0], delta[0, 0])])
        chi2["odometry" if abs(rank[b] - rank[a]) <= 2 else "loop"].append(float(e @ info @ e))
    for kind, values in chi2.items():
        v = np.array(values) if values else np.zeros(1)
        print(json.dumps({"bench": "edge_chi2", "graph": argv[1], "kind": kind, "edges": len(values),
                          "median": float(np.median(v)), "mean": float(v.mean()),
                          "p90": float(np.percentile(v, 90)),
                          "beyond_7.81": float((v > 7.81).mean())}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
