#!/usr/bin/env python3
"""Fails when an #include runs against the layers of the tree.

The folders are layers, bottom to top (docs/architecture.md):

  common/        geometry, the pose-graph model, every file format, metrics, simulator, mapping
  proto/         the tether.v1 API (its generated headers are included as "tether/v1/...")
  rpc/           gRPC plumbing: wire conversions, authorisation, serving, metrics
  client/        the C++ client library
  server/        the backend                   (common, rpc)
  frontend/      the frontend                  (common, rpc, client)
  cli/           the `tether` tools            (everything below; they embed the cores)
  bridges/ros2/  the DDS bridge                (common, rpc, client)

A file may include its own folder and the folders its layer lists. Besides, the cores never see
gRPC: nothing in common/, and nothing in server/ or frontend/ outside service/ and main.cc,
includes a generated "tether/v1/..." header or <grpcpp/...>.

  check_includes.py ROOT      check the tree at ROOT; exit 1 and one line per wrong include
  check_includes.py --self-test   check that the checker catches wrong includes
"""

import os
import re
import sys
import tempfile

PROTO = "tether"  # "tether/v1/*.pb.h": the generated library of proto/

# Each layer: the include roots it may use besides its own.
ALLOWED = {
    "common": {"common"},
    "rpc": {"common", "rpc", PROTO},
    "client": {"common", "rpc", "client", PROTO},
    "server": {"common", "rpc", "server", PROTO},
    "frontend": {"common", "rpc", "client", "frontend", PROTO},
    "cli": {"common", "rpc", "client", "server", "frontend", "cli", PROTO},
    "bridges": {"common", "rpc", "client", "bridges", PROTO},
}
# Roots that are not ours (quoted third-party headers).
EXTERNAL = {"absl"}
LAYERED_ROOTS = set(ALLOWED) | {PROTO, "tests", "bench"}

INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]')
SOURCE_SUFFIXES = (".h", ".hpp", ".cc", ".cpp")


def is_core(relative_path):
    """Files that must not see gRPC or the generated API."""
    parts = relative_path.split("/")
    if parts[0] == "common":
        return True
    if parts[0] in ("server", "frontend"):
        return not (len(parts) > 1 and (parts[1] == "service" or parts[1] == "main.cc"))
    return False


def check_file(root, relative_path):
    layer = relative_path.split("/")[0]
    allowed = ALLOWED[layer]
    problems = []
    with open(os.path.join(root, relative_path), encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, 1):
            match = INCLUDE.match(line)
            if not match:
                continue
            bracket, target = match.groups()
            target_root = target.split("/")[0]
            where = f"{relative_path}:{number}"
            if bracket == '"':
                if target_root in EXTERNAL or target_root not in LAYERED_ROOTS:
                    continue
                if target_root not in allowed:
                    problems.append(f'{where}: "{target}": {layer}/ may include only '
                                    f'{", ".join(sorted(allowed))}')
                    continue
            if is_core(relative_path) and (
                    (bracket == '"' and target_root == PROTO) or
                    (bracket == "<" and target.startswith("grpcpp/"))):
                problems.append(f"{where}: {target}: a core file includes gRPC or the "
                                "generated API (only service/ and main.cc may)")
    return problems


def check_tree(root):
    problems = []
    files = 0
    for layer in sorted(ALLOWED):
        top = os.path.join(root, layer)
        for directory, _, names in os.walk(top):
            for name in sorted(names):
                if not name.endswith(SOURCE_SUFFIXES):
                    continue
                relative = os.path.relpath(os.path.join(directory, name), root)
                relative = relative.replace(os.sep, "/")
                files += 1
                problems.extend(check_file(root, relative))
    return files, problems


def self_test():
    """A clean tree passes; every kind of wrong include is reported, each once."""
    cases = {
        "common/graph/a.h": '#include "server/solver/optimizer.h"\n',      # upwards
        "frontend/loops/b.cc": '#include "server/store/sqlite_store.h"\n',  # sideways
        "server/solver/c.cc": '#include "tether/v1/pose_graph.pb.h"\n',    # core sees the API
        "frontend/engine/d.h": "#include <grpcpp/grpcpp.h>\n",              # core sees gRPC
        "client/e.h": '#include "cli/commands.h"\n',                        # library on a tool
        "rpc/f.h": '#include "client/pose_graph_client.h"\n',               # plumbing upwards
    }
    clean = {
        "common/io/g.cc": '#include "common/geometry.h"\n#include "absl/status/status.h"\n',
        "server/service/h.cc": '#include "tether/v1/pose_graph.grpc.pb.h"\n#include <grpcpp/grpcpp.h>\n',
        "frontend/main.cc": '#include "client/channel_security.h"\n#include "rpc/serve.h"\n',
        "cli/i.cc": '#include "server/solver/optimizer.h"\n#include "frontend/odometry/x.h"\n',
        "bridges/ros2/j.cc": '#include "client/pose_graph_client.h"\n',
    }
    with tempfile.TemporaryDirectory() as root:
        for path, text in {**cases, **clean}.items():
            os.makedirs(os.path.dirname(os.path.join(root, path)), exist_ok=True)
            with open(os.path.join(root, path), "w") as f:
                f.write(text)
        files, problems = check_tree(root)
    reported = {p.split(":")[0] for p in problems}
    ok = files == len(cases) + len(clean) and reported == set(cases) and len(problems) == len(cases)
    if not ok:
        print(f"self-test failed: {files} files; reported {sorted(reported)}, "
              f"expected {sorted(cases)}")
        for p in problems:
            print("  " + p)
        return 1
    print(f"self-test: {len(cases)} wrong includes reported, {len(clean)} right ones passed")
    return 0


def main(argv):
    if len(argv) != 2:
        print("usage: check_includes.py ROOT | --self-test", file=sys.stderr)
        return 2
    if argv[1] == "--self-test":
        return self_test()
    root = argv[1]
    if not os.path.isdir(os.path.join(root, "common")):
        print(f"check_includes.py: {root}: no common/ folder (not the repository root?)",
              file=sys.stderr)
        return 2
    files, problems = check_tree(root)
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} include(s) against the layers in {files} files")
        return 1
    print(f"{files} files, every include runs downwards")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
