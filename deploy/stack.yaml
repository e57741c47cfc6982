# Docker Swarm (docs/deploy.md, "Several hosts"): what differs from deploy/compose.yaml when the
# same file is deployed as a stack:
#     docker stack deploy -c deploy/compose.yaml -c deploy/stack.yaml gazelab
# * the network spans the nodes (overlay, encrypted), still internal;
# * each secret is mounted as the containers' user, mode 0400: the swarm's default (root, 0444)
#   is refused by orchestrator/security.py. Outside a swarm compose ignores these fields (with a
#   warning), which is why they are here and not in compose.yaml;
# * the orchestrator runs once, on the manager, where GAZELAB_OUT is;
# * the workers are restarted when they fail; `docker service scale` sets their replicas.
x-secret: &secret
  uid: "${GAZELAB_UID:-0}"
  gid: "${GAZELAB_GID:-0}"
  mode: 0400

x-worker-deploy: &worker-deploy
  restart_policy:
    condition: on-failure

services:
  router:
    secrets: [{<<: *secret, source: users.txt, target: users.txt}]
    deploy:
      restart_policy:
        condition: on-failure
  orchestrator:
    secrets: [{<<: *secret, source: orchestrator.cred, target: orchestrator.cred}]
    deploy:
      restart_policy:
        condition: none
      placement:
        constraints: [node.role == manager]
  sim:
    secrets: [{<<: *secret, source: sim.cred, target: sim.cred}]
    deploy: *worker-deploy
  perception:
    secrets: [{<<: *secret, source: perception.cred, target: perception.cred}]
    deploy: *worker-deploy
  memory:
    secrets: [{<<: *secret, source: memory.cred, target: memory.cred}]
    deploy: *worker-deploy
  gaze:
    secrets: [{<<: *secret, source: gaze.cred, target: gaze.cred}]
    deploy: *worker-deploy
  arm:
    secrets: [{<<: *secret, source: arm.cred, target: arm.cred}]
    deploy: *worker-deploy

networks:
  gazelab:
    driver: overlay
    internal: true
    driver_opts:
      encrypted: "true"
