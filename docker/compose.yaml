# Tether on one host: tether-server and tether-frontend from one image, each with its own
# volume, TLS and the authorisation policy on both. From the repository root:
#   scripts/make-tls docker/tls --owner 10001:10001   # CA, certificate, tokens, policy.json
#   docker compose -f docker/compose.yaml up --build -d
#   build/cli/tether --server 127.0.0.1:50051 --tls-ca docker/tls/ca.pem \
#       --token-file docker/tls/ops.token map list
# Both ports are published on loopback only; publish them elsewhere for remote robots (TLS and
# the tokens protect them). Metrics: 127.0.0.1:9091 (server) and 127.0.0.1:9092 (frontend).
name: tether

services:
  tether-server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: tether:latest
    # --insecure lets only the plain-HTTP metrics endpoint listen off loopback: gRPC is TLS.
    command: [tether-server, --listen, "0.0.0.0:50051", --data-dir, /var/lib/tether/maps,
              --tls-cert, /etc/tether/tls/server.pem, --tls-key, /etc/tether/tls/server.key,
              --auth, /etc/tether/tls/policy.json, --metrics-listen, "0.0.0.0:9090", --insecure]
    environment:
      TETHER_SERVER: "127.0.0.1:50051"  # what the image's health check asks
      TETHER_TLS_CA: /etc/tether/tls/ca.pem
      TETHER_TLS_SERVER_NAME: tether-server
    volumes:
      - maps:/var/lib/tether
      - ./tls:/etc/tether/tls:ro
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9091:9090"
    # A drain finishes the calls in flight and a last durable write of live poses.
    stop_grace_period: 30s
    restart: unless-stopped

  tether-frontend:
    image: tether:latest
    depends_on:
      tether-server:
        condition: service_healthy
    command: [tether-frontend, --listen, "0.0.0.0:50052", --data-dir, /var/lib/tether/keyframes,
              --backend, "tether-server:50051", --backend-tls-ca, /etc/tether/tls/ca.pem,
              --backend-token-file, /etc/tether/tls/frontend.token,
              --tls-cert, /etc/tether/tls/server.pem, --tls-key, /etc/tether/tls/server.key,
              --auth, /etc/tether/tls/policy.json, --metrics-listen, "0.0.0.0:9090", --insecure]
    environment:
      TETHER_SERVER: "127.0.0.1:50052"
      TETHER_TLS_CA: /etc/tether/tls/ca.pem
      TETHER_TLS_SERVER_NAME: tether-frontend
    volumes:
      - keyframes:/var/lib/tether
      - ./tls:/etc/tether/tls:ro
    ports:
      - "127.0.0.1:50052:50052"
      - "127.0.0.1:9092:9090"
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  maps: {}
  keyframes: {}
