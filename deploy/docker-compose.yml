# The openvln stack, one service per container, on images deploy/build-images builds (nothing is
# pulled). docker-compose 1.29 and `docker compose` both read it.
#
#   deploy/build-images
#   OPENVLN_DATA=$PWD/data/small docker-compose -f deploy/docker-compose.yml up --scale simulator=2
#
# The trainer runs `openvln train all` through the services (SFT, value model, then RL) on the
# data in $OPENVLN_DATA (default ../data/small, made by `openvln dataset generate --scale small
# --fraction 0.25 --out data/small`); checkpoints and the recording land in
# $OPENVLN_CHECKPOINTS and $OPENVLN_RECORDINGS (default ../out/stack/...). Published on
# 127.0.0.1 only: the router (Zenoh, 7447), its REST API (8000: curl
# http://127.0.0.1:8000/openvln/metrics/curves/stack) and the dashboard (8080).
#
# For a browser on another machine, the `proxy` profile adds nginx with TLS and basic
# authentication in front of the dashboard and REST (GET only), published on every interface
# (8443), with REST bound to the router's loopback so that the proxy is its only way in:
#
#   scripts/make-proxy-secrets out/stack/proxy-secrets      # prints the password of `viewer`
#   OPENVLN_REST_IP=127.0.0.1 docker-compose -f deploy/docker-compose.yml --profile proxy up
#   curl --cacert out/stack/proxy-secrets/ca.pem -u viewer:PASSWORD https://localhost:8443/openvln/metrics/**
version: "3.9"

x-openvln: &openvln
  image: openvln:${OPENVLN_VERSION:-0.1.0}
  init: true
  restart: "no"
  depends_on: [router]
  volumes:
    # Read-write: the instruction embeddings are cached in DATA/embeddings.
    - ${OPENVLN_DATA:-../data/small}:/data
    - ${OPENVLN_CHECKPOINTS:-../out/stack/checkpoints}:/checkpoints
    - ${OPENVLN_RECORDINGS:-../out/stack/recordings}:/recordings

services:
  router:
    image: openvln:${OPENVLN_VERSION:-0.1.0}
    init: true
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--rest-port", "8000",
              "--rest-ip", "${OPENVLN_REST_IP:-0.0.0.0}"]
    ports:
      - "127.0.0.1:${OPENVLN_ZENOH_PORT:-7447}:7447"
      - "127.0.0.1:${OPENVLN_REST_PORT:-8000}:8000"
      # The proxy's (it lives in this container's network namespace).
      - "${OPENVLN_PROXY_BIND:-0.0.0.0}:${OPENVLN_PROXY_PORT:-8443}:8443"

  simulator:
    <<: *openvln
    command: ["serve", "simulator", "--connect", "tcp/router:7447"]

  policy:
    <<: *openvln
    command: ["serve", "policy", "--connect", "tcp/router:7447", "--id", "policy-0",
              "--from-run", "stack", "--fetch-dir", "/checkpoints/fetched", "--data", "/data"]

  value:
    <<: *openvln
    command: ["serve", "value", "--connect", "tcp/router:7447", "--id", "value-0",
              "--from-run", "stack", "--fetch-dir", "/checkpoints/fetched"]

  verifier:
    <<: *openvln
    command: ["serve", "verifier", "--connect", "tcp/router:7447", "--id", "verifier-0",
              "--data", "/data", "--config", "/opt/openvln/configs/stack.toml"]

  metrics:
    <<: *openvln
    command: ["serve", "metrics", "--connect", "tcp/router:7447", "--id", "metrics-0"]

  recorder:
    <<: *openvln
    command: ["serve", "recorder", "--connect", "tcp/router:7447", "--id", "recorder-0",
              "--keys", "openvln/**", "--out", "/recordings/stack.mcap"]

  trainer:
    <<: *openvln
    depends_on: [router, simulator, policy, value, verifier, metrics]
    working_dir: /checkpoints
    command: ["train", "all", "--connect", "tcp/router:7447", "--data", "/data",
              "--config", "/opt/openvln/configs/stack.toml", "--out", "stack"]

  dashboard:
    image: openvln-dashboard:${OPENVLN_VERSION:-0.1.0}
    init: true
    depends_on: [router]
    command: ["--connect", "tcp/router:7447", "--host", "0.0.0.0", "--port", "8080"]
    ports:
      - "127.0.0.1:${OPENVLN_DASHBOARD_PORT:-8080}:8080"

  proxy:
    image: openvln-base:${OPENVLN_VERSION:-0.1.0}
    profiles: ["proxy"]
    init: true
    # The router's network namespace: its loopback REST port is reachable here only.
    network_mode: "service:router"
    depends_on: [router, dashboard]
    volumes:
      - ./proxy/nginx.conf:/etc/openvln/nginx.conf:ro
      - ${OPENVLN_PROXY_SECRETS:-../out/stack/proxy-secrets}:/secrets:ro
    command: ["nginx", "-c", "/etc/openvln/nginx.conf", "-g", "daemon off;"]
