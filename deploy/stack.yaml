# Docker Swarm (docs/deploy.md, "Several hosts"): what differs from deploy/compose.yaml when the
# same file is deployed as a stack:
#     docker stack deploy -c deploy/compose.yaml -c deploy/stack.yaml gazelab
# * the network spans the nodes (overlay, encrypted), still internal;
# * each secret is mounted as the containers' user, mode 0400: the swarm's default (root, 0444)
#   is refused by orchestrator/run/security.py. Outside a swarm compose ignores these fields (with a
#   warning), which is why they are here and not in compose.yaml;
# * the router's name resolves to its task's address (endpoint_mode dnsrr), not to an IPVS VIP;
# * the orchestrator runs once, on the manager, where GAZELAB_OUT is;
# * the workers are restarted when they fail; `docker service scale` sets their replicas.
x-secret: &secret
  uid: "${GAZELAB_UID:-0}"
  gid: "${GAZELAB_GID:-0}"
  mode: 0400

# compose's `tmpfs: [/tmp]` is dropped by `docker stack deploy` without a word (tried: /tmp was the
# read-only image's, and the report's matplotlib could not make its cache there); a tmpfs mount
# is what services take. The orchestrator's list is merged with compose.yaml's /data by target.
x-tmp: &tmp {type: tmpfs, target: /tmp}

x-worker-deploy: &worker-deploy
  restart_policy:
    condition: on-failure

services:
  router:
    secrets: [{<<: *secret, source: users.txt, target: users.txt}]
    volumes: [*tmp]
    deploy:
      # `router` resolves to the router's own address, not to a virtual IP in front of it: the VIP
      # is IPVS, which a kernel without CONFIG_IP_VS (this machine's) lacks, and then nothing
      # reaches the router (tried). One replica and long-lived links gain nothing from the VIP.
      endpoint_mode: dnsrr
      restart_policy:
        condition: on-failure
  orchestrator:
    secrets: [{<<: *secret, source: orchestrator.cred, target: orchestrator.cred}]
    volumes: [*tmp]
    deploy:
      restart_policy:
        condition: none
      placement:
        constraints: [node.role == manager]
  sim:
    secrets: [{<<: *secret, source: sim.cred, target: sim.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy
  perception:
    secrets: [{<<: *secret, source: perception.cred, target: perception.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy
  memory:
    secrets: [{<<: *secret, source: memory.cred, target: memory.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy
  gaze:
    secrets: [{<<: *secret, source: gaze.cred, target: gaze.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy
  arm-left:
    secrets: [{<<: *secret, source: arm-left.cred, target: arm-left.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy
  arm-right:
    secrets: [{<<: *secret, source: arm-right.cred, target: arm-right.cred}]
    volumes: [*tmp]
    deploy: *worker-deploy

networks:
  gazelab:
    driver: overlay
    internal: true
    driver_opts:
      encrypted: "true"
