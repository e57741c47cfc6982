# Several hosts (docs/deploy.md): with deploy/compose.yaml, publish the router's port on the host
# and let the network reach beyond this host. On the router's host:
#     docker-compose -f deploy/compose.yaml -f deploy/compose.hosts.yaml -p gazelab up -d
# On every other host, only workers, joined to the first host's router:
#     GAZELAB_ROUTER=tcp/ROUTERHOST:7447 docker-compose -f deploy/compose.yaml -f deploy/compose.hosts.yaml \
#         -p gazelab up -d --no-deps --scale sim=2 ... sim perception memory arm-left arm-right gaze
# The port is then open to anyone who can reach the host: logins and access rules still apply to
# every client, but the traffic is not encrypted; use TLS across networks you do not own
# (docs/security.md, ZENOH_CONFIG) or a VPN.
services:
  router:
    ports: ["${GAZELAB_ROUTER_PORT:-7447}:7447"]

networks:
  gazelab:
    internal: false
