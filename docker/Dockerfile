# Tether's services and CLI in one image: tether-server (the default command), tether-frontend,
# tether (with tether-remote and tether-reconstruct, which it runs for its service commands and
# `reconstruct`) and tether-dds. Build from the repository root:
#   docker build -f docker/Dockerfile -t tether .
#   buildah bud --isolation chroot --network host -f docker/Dockerfile -t tether .
# The build stage compiles only the services (no tests, benchmarks or PCL); the runtime stage
# holds the binaries and the Debian packages of the shared libraries they load, and runs as an
# unprivileged user.

FROM debian:bookworm AS build
COPY scripts/bootstrap scripts/runtime-packages /src/scripts/
RUN /src/scripts/bootstrap --services \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends ccache \
 && rm -rf /var/lib/apt/lists/*
COPY CMakeLists.txt /src/
COPY cmake /src/cmake
COPY proto /src/proto
COPY common /src/common
COPY server /src/server
COPY frontend /src/frontend
COPY rpc /src/rpc
COPY client /src/client
COPY cli /src/cli
COPY bridges /src/bridges
# ccache's directory is a build cache (kept between builds by BuildKit and buildah alike).
ENV CCACHE_DIR=/var/cache/ccache
RUN --mount=type=cache,target=/var/cache/ccache \
    cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
          -DTETHER_BUILD_TESTS=OFF -DTETHER_BUILD_BENCH=OFF \
 && cmake --build /build --target tether_server tether_frontend tether_cli tether_dds_bridge \
 && mkdir -p /out/bin \
 && cp /build/server/tether-server /build/frontend/tether-frontend /build/cli/tether \
       /build/cli/tether-remote /build/cli/tether-reconstruct /build/bridges/ros2/tether-dds /out/bin/ \
 && strip /out/bin/* \
 && /src/scripts/runtime-packages /out/bin/* > /out/runtime-packages

FROM debian:bookworm
COPY --from=build /out/runtime-packages /tmp/runtime-packages
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive xargs -a /tmp/runtime-packages \
      apt-get install -y -q --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages \
 && useradd --uid 10001 --user-group --home-dir /var/lib/tether --create-home \
      --shell /usr/sbin/nologin tether
COPY --from=build /out/bin/ /usr/local/bin/
USER tether
WORKDIR /var/lib/tether
# Maps (server) or keyframes (frontend) live under here: mount a volume on it. No VOLUME line:
# an anonymous volume would hide a forgotten mount until the container is removed.
EXPOSE 50051 50052
# The health check asks the service in this container through the same gRPC health protocol
# that load balancers use; TETHER_SERVER and TETHER_TLS_* (see `tether --help`) say where and
# how, e.g. TETHER_SERVER=127.0.0.1:50052 for a frontend, TETHER_TLS_CA for a TLS listener.
ENV TETHER_SERVER=127.0.0.1:50051
HEALTHCHECK --interval=10s --timeout=6s --start-period=10s --retries=3 \
  CMD ["tether", "health", "--timeout", "5"]
# Off loopback a service needs TLS (--tls-cert/--tls-key) or an explicit --insecure; the
# default command expects the certificate and key mounted under /etc/tether/tls.
CMD ["tether-server", "--listen", "0.0.0.0:50051", "--data-dir", "/var/lib/tether/maps", \
     "--tls-cert", "/etc/tether/tls/server.pem", "--tls-key", "/etc/tether/tls/server.key"]
