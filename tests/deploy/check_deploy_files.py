#!/usr/bin/env python3
"""The deployment files must run the binaries they name: every flag in a command of
docker/Dockerfile, docker/compose.yaml and docker/k8s/*.yaml is one the binary's --help lists,
every data dir is on a mounted volume, health checks ask the port the service listens on, and
in the Kubernetes manifests the shard counts match the replica counts and the frontends list
every server shard in order. Nothing here starts a container; scripts/container-test does.

usage: check_deploy_files.py REPO_ROOT TETHER_SERVER TETHER_FRONTEND TETHER_CLI
"""
import glob
import json
import os
import re
import shlex
import subprocess
import sys

import yaml

root, server_bin, frontend_bin, cli_bin = sys.argv[1:5]
binaries = {"tether-server": server_bin, "tether-frontend": frontend_bin, "tether": cli_bin}
failures = []
help_cache = {}


def fail(where, message):
    failures.append(f"{where}: {message}")


def help_text(binary, subcommand):
    key = (binary, subcommand)
    if key not in help_cache:
        argv = [binaries[binary]] + ([subcommand] if subcommand else []) + ["--help"]
        help_cache[key] = subprocess.run(argv, capture_output=True, text=True).stdout
    return help_cache[key]


def flag_value(tokens, flag):
    for i, token in enumerate(tokens):
        if token == flag and i + 1 < len(tokens):
            return tokens[i + 1]
        if token.startswith(flag + "="):
            return token.split("=", 1)[1]
    return None


def check_command(where, tokens):
    """Checks one command line; returns its tokens from the binary on."""
    if tokens[:2] == ["sh", "-c"]:
        tokens = shlex.split(tokens[2])
        if tokens and tokens[0] == "exec":
            tokens = tokens[1:]
    if not tokens or tokens[0] not in binaries:
        fail(where, f"runs {tokens[:1]}, not one of {sorted(binaries)}")
        return []
    binary = tokens[0]
    subcommand = tokens[1] if binary == "tether" and len(tokens) > 1 and not tokens[1].startswith("-") else ""
    text = help_text(binary, subcommand)
    if not text:
        fail(where, f"'{binary} {subcommand} --help' printed nothing")
    for token in tokens[1:]:
        if token.startswith("--"):
            flag = token.split("=", 1)[0]
            if not re.search(r"(?<![\w-])" + re.escape(flag) + r"(?![\w-])", text):
                fail(where, f"{binary} {subcommand} has no flag {flag}")
    return tokens


def port_of(address):
    return address.rsplit(":", 1)[1] if address and ":" in address else None


def check_service(where, tokens, env, mounts):
    """A service's command: data dir on a mount, health check on the listen port."""
    if not tokens or tokens[0] not in ("tether-server", "tether-frontend"):
        return
    data_dir = flag_value(tokens, "--data-dir")
    if not data_dir or not any(data_dir == m or data_dir.startswith(m.rstrip("/") + "/") for m in mounts):
        fail(where, f"--data-dir {data_dir} is on none of the volumes {sorted(mounts)}")
    listen = flag_value(tokens, "--listen")
    health = env.get("TETHER_SERVER", "127.0.0.1:50051")
    if port_of(listen) != port_of(health):
        fail(where, f"listens on {listen} but its health check asks {health}")
    if flag_value(tokens, "--tls-cert") and "TETHER_TLS_CA" not in env and where != "docker/Dockerfile":
        fail(where, "listens with TLS but its health check has no TETHER_TLS_CA")


# docker/Dockerfile: the default command and the health check.
dockerfile = open(os.path.join(root, "docker/Dockerfile")).read().replace("\\\n", " ")
cmd = re.search(r"^CMD\s+(\[.*\])\s*$", dockerfile, re.M)
health = re.search(r"^HEALTHCHECK .*CMD\s+(\[.*\])\s*$", dockerfile, re.M)
if not cmd or not health:
    fail("docker/Dockerfile", "no CMD or HEALTHCHECK in exec form")
else:
    check_command("docker/Dockerfile", json.loads(health.group(1)))
    env = dict(re.findall(r"^ENV\s+(\w+)=(\S+)", dockerfile, re.M))
    mounts = ["/var/lib/tether"]  # what the compose file and the manifests mount
    check_service("docker/Dockerfile", check_command("docker/Dockerfile", json.loads(cmd.group(1))), env, mounts)

# docker/compose.yaml
compose = yaml.safe_load(open(os.path.join(root, "docker/compose.yaml")))
for name, service in compose["services"].items():
    where = f"docker/compose.yaml {name}"
    mounts = [v.split(":")[1] for v in service.get("volumes", [])]
    check_service(where, check_command(where, service["command"]), service.get("environment", {}), mounts)

# docker/k8s/*.yaml
statefulsets = {}
for path in sorted(glob.glob(os.path.join(root, "docker/k8s/*.yaml"))):
    for doc in yaml.safe_load_all(open(path)):
        if not doc or doc.get("kind") != "StatefulSet":
            continue
        name = doc["metadata"]["name"]
        spec = doc["spec"]
        statefulsets[name] = spec
        pod = spec["template"]["spec"]
        claims = {c["metadata"]["name"] for c in spec.get("volumeClaimTemplates", [])}
        for container in pod["containers"]:
            where = f"{os.path.relpath(path, root)} {container['name']}"
            env = {e["name"]: e.get("value", "") for e in container.get("env", [])}
            mounts = [m["mountPath"] for m in container.get("volumeMounts", []) if m["name"] in claims]
            tokens = check_command(where, container.get("command", []) + container.get("args", []))
            check_service(where, tokens, env, mounts)
            for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
                if probe not in container:
                    fail(where, f"no {probe}")
                else:
                    probe_tokens = check_command(f"{where} {probe}", container[probe]["exec"]["command"])
                    own_timeout = float(flag_value(probe_tokens, "--timeout") or 5)
                    if container[probe].get("timeoutSeconds", 1) <= own_timeout:
                        fail(where, f"{probe} timeoutSeconds must exceed the health check's --timeout {own_timeout:g}")
            shard = flag_value(tokens, "--shard")
            if shard and shard.split("/")[-1] != str(spec["replicas"]):
                fail(where, f"--shard {shard} but {spec['replicas']} replicas")
            statefulsets[name]["_tokens"] = tokens

servers = statefulsets.get("tether-server")
frontends = statefulsets.get("tether-frontend")
if not servers or not frontends:
    fail("docker/k8s", "needs the tether-server and tether-frontend StatefulSets")
else:
    backend = flag_value(frontends["_tokens"], "--backend") or ""
    expected = ",".join(f"tether-server-{k}.tether-server:50051" for k in range(servers["replicas"]))
    if backend != expected:
        fail("docker/k8s tether-frontend", f"--backend {backend}, expected every server shard in order: {expected}")

for line in failures:
    print("deployment files:", line)
print(f"{len(failures)} failed" if failures else "deployment files: every command checked")
sys.exit(1 if failures else 0)
