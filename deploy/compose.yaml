# gazelab's sweeps in containers (issue 10; docs/deploy.md): a Zenoh router, a pool of long-lived
# workers of each kind, and the orchestrator, which runs one sweep on the pool, writes the report
# and exits. Every trial needs one worker of each role (the left and the right arm are roles of
# their own, each with its own login: docs/security.md), so the replicas set how many trials run
# at once: N of each gives N.
#
# The one command (builds the images and the secrets, runs the sweep, leaves the store and the
# report on the host, removes the containers):
#     deploy/sweep.sh paper
# By hand, with either spelling of compose (docker-compose 1.29, or the v2 plugin `docker compose`):
#     export GAZELAB_UID=$(id -u) GAZELAB_GID=$(id -g) GAZELAB_SWEEP=quick
#     docker-compose -f deploy/compose.yaml -p gazelab up -d --scale sim=3 --scale perception=3 \
#         --scale memory=3 --scale gaze=3 --scale arm-left=3 --scale arm-right=3
#     docker compose  -f deploy/compose.yaml -p gazelab up -d ...        (the same arguments)
#     docker wait gazelab_orchestrator_1        (v2 names it gazelab-orchestrator-1)
#     docker-compose -f deploy/compose.yaml -p gazelab down -v
#
# Settings (the environment, or an .env file next to this one):
#   GAZELAB_SWEEP       the sweep: a named one (paper, quick, ...) or /data/FILE.toml (default paper)
#   GAZELAB_SWEEP_ARGS  more arguments of `gazelab sweep`, e.g. "--trials 2 --duration 60"
#   GAZELAB_OUT         host folder mounted on /data: NAME.db and NAME-report/ end up there (./out,
#                       next to this file); it must exist and be writable by GAZELAB_UID
#   GAZELAB_SECRETS     host folder of the router's secrets (./secrets, next to this file), made
#                       beforehand (deploy/sweep.sh does it); 0700, files 0600, GAZELAB_UID's own
#   GAZELAB_UID, GAZELAB_GID  the user every container runs as: the owner of the secrets and of
#                       GAZELAB_OUT (default 0:0); the secrets' files are refused under another user
#   GAZELAB_IMAGE       the project image (gazelab:latest, deploy/build.sh)
#   GAZELAB_LEASE_MS    the workers' Zenoh lease: how soon a frozen worker is seen gone (1000)
#   GAZELAB_ROUTER      the router the workers and the orchestrator join (tcp/router:7447, this
#                       file's); another host's, for workers there (docs/deploy.md, several hosts)
#
# Security (docs/security.md): the router asks every process for its login and its access rules
# let each worker kind publish only its own keys. Each container gets only its own credential, a
# compose secret mounted read-only at /run/secrets/<user>.cred (the router: users.txt); none is in
# the image. The router listens on the compose network only: no port is published on the host,
# and the network is internal (no container reaches anything outside it).
# Kept to what docker-compose 1.29, the compose v2 plugin and `docker stack deploy` all read:
# deploy.replicas (1.29 honours it, --scale overrides it), file secrets, extension fields.

x-gazelab: &gazelab
  image: ${GAZELAB_IMAGE:-gazelab:latest}
  user: "${GAZELAB_UID:-0}:${GAZELAB_GID:-0}"
  init: true
  read_only: true
  tmpfs: [/tmp]
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  networks: [gazelab]
  environment: &environment
    # one compute thread per process: several workers share each core
    OMP_NUM_THREADS: "1"
    OPENBLAS_NUM_THREADS: "1"
    # the host's OpenBLAS kernel, if it names one: the visual memory's weighted moments are one BLAS
    # product, and its last bits (so a trial) follow the kernel (docs/choices.md, "Trials and the clock")
    OPENBLAS_CORETYPE: ${OPENBLAS_CORETYPE:-}
    MKL_NUM_THREADS: "1"
    PYTHONWARNINGS: ignore

x-worker: &worker
  <<: *gazelab
  depends_on: [router]
  restart: on-failure
  deploy:
    replicas: 2

services:
  router:
    <<: *gazelab
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--secrets", "/run/secrets"]
    restart: on-failure
    secrets: [users.txt]

  orchestrator:
    <<: *gazelab
    depends_on: [router]
    restart: "no"
    environment:
      <<: *environment
      GAZELAB_SWEEP: ${GAZELAB_SWEEP:-paper}
      GAZELAB_SWEEP_ARGS: ${GAZELAB_SWEEP_ARGS:-}
      GAZELAB_ROUTER: ${GAZELAB_ROUTER:-tcp/router:7447}
    volumes: ["${GAZELAB_OUT:-./out}:/data"]
    secrets: [orchestrator.cred]
    # the store is NAME.db (a sweep file's stem); run again, the same command resumes it. The
    # sweep gives up on a router that does not answer within 10 s, so it first waits for the
    # router's port (a container started is not yet a router listening, on a busy host)
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -e
        python - <<'WAIT'
        import os, socket, sys, time
        host, port = os.environ["GAZELAB_ROUTER"].split("/", 1)[1].rsplit(":", 1)
        for _ in range(600):
            try:
                socket.create_connection((host.strip("[]"), int(port)), 1).close()
                sys.exit(0)
            except OSError:
                time.sleep(0.5)
        sys.exit("no router answers at " + os.environ["GAZELAB_ROUTER"])
        WAIT
        name=$$(basename "$$GAZELAB_SWEEP" .toml)
        db=/data/$$name.db
        resume=
        [ -f "$$db" ] && resume=--resume
        gazelab sweep "$$GAZELAB_SWEEP" $$GAZELAB_SWEEP_ARGS $$resume --quiet --transport zenoh \
            --router "$$GAZELAB_ROUTER" --secrets /run/secrets --db "$$db"
        gazelab report --db "$$db" --out "/data/$$name-report"

  sim:
    <<: *worker
    command: ["serve", "sim", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [sim.cred]

  perception:
    <<: *worker
    command: ["serve", "perception", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [perception.cred]

  memory:
    <<: *worker
    command: ["serve", "memory", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [memory.cred]

  gaze:
    <<: *worker
    command: ["serve", "gaze", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [gaze.cred]

  arm-left:
    <<: *worker
    command: ["serve", "arm-left", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [arm-left.cred]

  arm-right:
    <<: *worker
    command: ["serve", "arm-right", "--connect", "${GAZELAB_ROUTER:-tcp/router:7447}", "--secrets", "/run/secrets",
              "--lease-ms", "${GAZELAB_LEASE_MS:-1000}"]
    secrets: [arm-right.cred]

networks:
  gazelab:
    internal: true

secrets:
  users.txt:
    file: ${GAZELAB_SECRETS:-./secrets}/users.txt
  orchestrator.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/orchestrator.cred
  sim.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/sim.cred
  perception.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/perception.cred
  memory.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/memory.cred
  gaze.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/gaze.cred
  arm-left.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/arm-left.cred
  arm-right.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/arm-right.cred
