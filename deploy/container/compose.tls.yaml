# Over compose.yaml: the router takes TLS links only, with user/password and the run's
# access control; the coordinator and one service per island hold their own credentials.
# Before: make the credentials and the router config into ARCHIPEL_TLS (an absolute path;
# it is mounted at the same path, so the paths inside the configs hold), readable by the
# containers' user 10001:
#   deploy/tls/make-certs.sh $ARCHIPEL_TLS            # router certificate for DNS:router
#   python3 deploy/acl/make-acl.py --run r1 --islands 2 \
#       --router-config $ARCHIPEL_TLS/router-usrpwd.json5 -o $ARCHIPEL_TLS/router-acl.json5
#   sudo chown -R 10001 $ARCHIPEL_TLS
# Mutual TLS instead: use router-mtls.json5 and the *-mtls.json5 client configs.
# More islands: copy island-1 (id, credentials) and raise --islands in the coordinator.
x-tls: &tls
  volumes:
    - runs:/data
    - ${ARCHIPEL_TLS:?set ARCHIPEL_TLS to the folder of make-certs.sh}:${ARCHIPEL_TLS}:ro

services:
  router:
    command: ["-c", "${ARCHIPEL_TLS}/router-acl.json5"]
    volumes:
      - ${ARCHIPEL_TLS}:${ARCHIPEL_TLS}:ro

  coordinator:
    <<: *tls
    environment:
      ARCHIPEL_ZENOH_CONFIG: ${ARCHIPEL_TLS}/coordinator-usrpwd.json5
    command:
      - coordinator
      - ${ARCHIPEL_SCENARIO:-/opt/archipel/src/scenarios/paper.toml}
      - --run=${ARCHIPEL_RUN:-r1}
      - --islands=2
      - --generations=${ARCHIPEL_GENERATIONS:-1100}
      - --out=/data/${ARCHIPEL_RUN:-r1}
      - --mode=client
      - --connect=tls/router:7447
      - --quiet

  # the replicas of compose.yaml cannot hold one island's credentials each
  island:
    deploy:
      replicas: 0

  island-0: &island
    <<: *tls
    image: archipel:latest
    init: true
    environment:
      ARCHIPEL_ZENOH_CONFIG: ${ARCHIPEL_TLS}/island-0-usrpwd.json5
    command:
      - island
      - --connect=tls/router:7447
      - --run=${ARCHIPEL_RUN:-r1}
      - --id=0
      - --mode=client
      - --timeout=120
    stop_grace_period: 30s
    # restarted after a crash, it joins again as island 0 and resumes from its checkpoint
    restart: on-failure
    depends_on:
      - router
      - coordinator

  island-1:
    <<: *island
    environment:
      ARCHIPEL_ZENOH_CONFIG: ${ARCHIPEL_TLS}/island-1-usrpwd.json5
    command:
      - island
      - --connect=tls/router:7447
      - --run=${ARCHIPEL_RUN:-r1}
      - --id=1
      - --mode=client
      - --timeout=120
