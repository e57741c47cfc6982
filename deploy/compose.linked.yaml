# Way 2 of docs/deploy.md in containers (issue 23): one compose project per "host", each on its own
# internal network, linked ONLY through their routers, over TLS with logins and access rules. An
# override of deploy/compose.yaml: the router also joins a third network, the link, that only
# routers join; there it listens on TLS (and the other hosts' routers connect to it); on its own
# project's network it listens on plain TCP for its own processes. A container of one project
# cannot reach any container of another (tests/deploy/test_linked.py checks it).
#
# Once, on the host(s): the link network, the secrets (one folder for the whole deployment) and
# the certificates, whose names are the routers' names on the link network (router-NAME):
#     docker network create --internal gazelab-link
#     gazelab certs --out certs --host a=router-a --host b=router-b
# Host a: its router, its workers and the orchestrator (the sweep and the store):
#     export GAZELAB_UID=$(id -u) GAZELAB_GID=$(id -g) GAZELAB_SECRETS=$PWD/secrets GAZELAB_OUT=$PWD/out
#     GAZELAB_HOST=a GAZELAB_TLS=$PWD/certs/a \
#       docker-compose -f deploy/compose.yaml -f deploy/compose.linked.yaml -p gazelab-a up -d \
#       --scale sim=1 --scale perception=1 --scale memory=1 --scale gaze=1 --scale arm-left=1 --scale arm-right=1
# Host b: its router, linked to a's, and its workers (no orchestrator):
#     GAZELAB_HOST=b GAZELAB_TLS=$PWD/certs/b GAZELAB_LINK_TO=tls/router-a:7448 \
#       docker-compose -f deploy/compose.yaml -f deploy/compose.linked.yaml -p gazelab-b up -d \
#       --scale sim=1 ... router sim perception memory gaze arm-left arm-right
# Across real hosts the link network would be an overlay network (a swarm's, `--attachable`) or
# the hosts' own network with the TLS port published; not tried here (docs/deploy.md).
#
# Settings, besides compose.yaml's:
#   GAZELAB_HOST          this project's router name on the link network: router-$GAZELAB_HOST (a)
#   GAZELAB_TLS           host folder of this router's certificates (`gazelab certs` makes CERTS/NAME:
#                         ca.pem, router.pem, router.key, GAZELAB_UID's own), mounted read-only
#   GAZELAB_LINK_TO       the router to link to, e.g. tls/router-a:7448 (none: this one only listens)
#   GAZELAB_LINK_NETWORK  the link network, made beforehand (gazelab-link)
#   GAZELAB_ROUTER_LEASE_MS  the routers' lease: how soon a silent linked router is dropped (2000)

services:
  router:
    # plain TCP on the project's own network only (router-local is this router's name there, and
    # nowhere else); TLS on the link network only (router-NAME)
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -e
        link=
        [ -n "$$GAZELAB_LINK_TO" ] && link="--connect $$GAZELAB_LINK_TO"
        exec gazelab router --listen tcp/router-local:7447 --listen "tls/router-$$GAZELAB_HOST:7448" \
            --tls /certs --secrets /run/secrets --lease-ms "$$GAZELAB_ROUTER_LEASE_MS" $$link
    environment:
      GAZELAB_HOST: ${GAZELAB_HOST:-a}
      GAZELAB_LINK_TO: ${GAZELAB_LINK_TO:-}
      GAZELAB_ROUTER_LEASE_MS: ${GAZELAB_ROUTER_LEASE_MS:-2000}
    volumes: ["${GAZELAB_TLS:-./certs/a}:/certs:ro"]
    secrets: [users.txt, router.cred]
    networks:
      gazelab:
        aliases: [router-local]
      link:
        aliases: ["router-${GAZELAB_HOST:-a}"]

networks:
  link:
    external: true
    name: ${GAZELAB_LINK_NETWORK:-gazelab-link}

secrets:
  router.cred:
    file: ${GAZELAB_SECRETS:-./secrets}/router.cred
