# A whole run on one machine (or the router and coordinator of a larger one): a zenoh router
# (the official image), the coordinator and N islands, all clients of the router.
#   docker compose -f deploy/container/compose.yaml up --build          (plain tcp)
#   docker compose -f deploy/container/compose.yaml -f deploy/container/compose.tls.yaml up
#                                          (TLS, user/password and access control; see README)
# Settings from the environment or an .env file next to this one: ARCHIPEL_RUN (r1),
# ARCHIPEL_ISLANDS (2), ARCHIPEL_SCENARIO (/opt/archipel/src/scenarios/paper.toml),
# ARCHIPEL_GENERATIONS (1100), and ARCHIPEL_SECRET, the run secret every message is
# authenticated with (required: `openssl rand -hex 32`; docs/security.md). Results: the
# volume "runs", folder /data/<run>.
# Islands on other machines: `archipel island --connect tcp/THIS_HOST:7447 --mode client`.
name: archipel

x-archipel: &archipel
  image: archipel:latest
  build:
    context: ../..
    dockerfile: deploy/container/Containerfile
  init: true
  environment:
    ARCHIPEL_SECRET: ${ARCHIPEL_SECRET:?set ARCHIPEL_SECRET to 64 hex digits (openssl rand -hex 32)}
  volumes:
    - runs:/data
  depends_on:
    - router

services:
  router:
    image: eclipse/zenoh:1.10.2
    init: true
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      # spare receive threads: a host that stops reading must not stall the rest
      # (deploy/README.md, "Cluster settings and reconnection")
      ZENOH_RUNTIME: "(rx: (worker_threads: 8))"
    ports:
      - "7447:7447/tcp"
    restart: unless-stopped

  coordinator:
    <<: *archipel
    command:
      - coordinator
      - ${ARCHIPEL_SCENARIO:-/opt/archipel/src/scenarios/paper.toml}
      - --run=${ARCHIPEL_RUN:-r1}
      - --islands=${ARCHIPEL_ISLANDS:-2}
      - --generations=${ARCHIPEL_GENERATIONS:-1100}
      - --out=/data/${ARCHIPEL_RUN:-r1}
      - --mode=client
      - --connect=tcp/router:7447
      - --quiet
    # docker stop sends SIGTERM: the run stops cleanly and its results are written
    stop_grace_period: 90s
    restart: "no"

  island:
    <<: *archipel
    command:
      - island
      - --connect=tcp/router:7447
      - --run=${ARCHIPEL_RUN:-r1}
      - --mode=client
      - --timeout=120
    deploy:
      replicas: ${ARCHIPEL_ISLANDS:-2}
    stop_grace_period: 30s
    # a replica restarted after a crash joins again with a new id (from scratch); the
    # per-island services of compose.tls.yaml (--id) resume from their checkpoint instead
    restart: on-failure
    depends_on:
      - router
      - coordinator

volumes:
  runs:
