#!/usr/bin/env bash
# Run a sweep in containers with deploy/compose.yaml (issue 10; docs/deploy.md), in one command:
#   1. the images (deploy/build.sh: what is missing is built, the rest comes from its caches);
#   2. the router's secrets, made once in a folder of the host (0700, this user's own);
#   3. `compose up`: the router, N trials' worth of workers (N of each role, each arm a role) and the
#      orchestrator, which runs the sweep on them and then `gazelab report`;
#   4. waits for the orchestrator, then removes the containers and the network (`down -v`).
# The store OUT/NAME.db and the report OUT/NAME-report/ stay on the host. Run again, the same
# command resumes the sweep: only the trials not stored yet are run.
#
# Usage: deploy/sweep.sh [SWEEP] [options] [-- MORE SWEEP ARGUMENTS]
#   SWEEP                  paper (default), sensitivity, noise, fov, quick, ablation, or FILE.toml
#                          (a host file: copied into OUT, which the containers see as /data)
#   --out DIR              host folder for the store and the report (default ./out)
#   --trials-at-once N     sets of workers, so trials run at once (default: two per host core, as
#                          `gazelab up`: a trial alone leaves its core idle a fifth of the time)
#   --secrets DIR          the router's secrets (default deploy/secrets; made if missing)
#   --project NAME         compose project name (default gazelab)
#   --no-build             use the images as they are (gazelab:latest must exist)
#   -- ARGS                passed to `gazelab sweep`, e.g. -- --trials 2 --duration 60
# Environment: COMPOSE, the compose command (default `docker compose` if the v2 plugin is there,
# else docker-compose); GAZELAB_IMAGE (default gazelab:latest).
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
SWEEP=paper
OUT=./out
SECRETS=$HERE/secrets
PROJECT=gazelab
SETS=$((2 * $(nproc 2>/dev/null || echo 1)))
BUILD=1
EXTRA=()
IMAGE=${GAZELAB_IMAGE:-gazelab:latest}

die() { echo "sweep.sh: $*" >&2; exit 1; }
usage() { echo "sweep.sh: $*" >&2; exit 2; }

SEEN_SWEEP=0
while [ $# -gt 0 ]; do
    case "$1" in
        --out) [ $# -ge 2 ] || usage "--out needs a folder"; OUT=$2; shift ;;
        --trials-at-once) [ $# -ge 2 ] || usage "--trials-at-once needs a number"; SETS=$2; shift ;;
        --secrets) [ $# -ge 2 ] || usage "--secrets needs a folder"; SECRETS=$2; shift ;;
        --project) [ $# -ge 2 ] || usage "--project needs a name"; PROJECT=$2; shift ;;
        --no-build) BUILD=0 ;;
        -h|--help) sed -n '2,23p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        --) shift; EXTRA=("$@"); break ;;
        -*) usage "unknown option '$1' (try --help)" ;;
        *) [ "$SEEN_SWEEP" = 0 ] || usage "one sweep at a time ('$SWEEP', then '$1')"; SWEEP=$1; SEEN_SWEEP=1 ;;
    esac
    shift
done
[[ "$SETS" =~ ^[1-9][0-9]{0,2}$ ]] || usage "--trials-at-once must be a whole number in [1, 999], not '$SETS'"
[[ "$PROJECT" =~ ^[a-z0-9][a-z0-9_-]*$ ]] || usage "--project must be lower-case letters, digits, '_' or '-', not '$PROJECT'"
case "$SWEEP" in *.toml) [ -f "$SWEEP" ] || usage "no sweep file '$SWEEP'" ;; esac

if [ -n "${COMPOSE:-}" ]; then
    read -r -a DC <<<"$COMPOSE"
elif docker compose version >/dev/null 2>&1; then
    DC=(docker compose)
elif command -v docker-compose >/dev/null 2>&1; then
    DC=(docker-compose)
else
    die "neither 'docker compose' (the v2 plugin) nor docker-compose is installed"
fi
docker info >/dev/null 2>&1 || die "the Docker engine does not answer ('docker info' fails)"

# 1. The images.
if [ "$BUILD" = 1 ]; then
    "$HERE/build.sh" --tag "$IMAGE"
fi
docker image inspect "$IMAGE" >/dev/null 2>&1 || die "no image $IMAGE (run deploy/build.sh, or drop --no-build)"

# 2. The secrets, made by the image's gazelab as this user (deploy/compose.yaml mounts each
#    container's own file; security.py refuses files of another user or readable by others).
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
if [ ! -f "$SECRETS/users.txt" ]; then
    mkdir -p -m 700 "$SECRETS"
    docker run --rm --network none --user "$(id -u):$(id -g)" -v "$(cd "$SECRETS" && pwd):/secrets" \
        --entrypoint python "$IMAGE" -c "from orchestrator.run.security import make_secrets; make_secrets('/secrets')" \
        || die "could not make the secrets in $SECRETS"
    echo "sweep.sh: made the router's secrets in $SECRETS"
fi
SECRETS=$(cd "$SECRETS" && pwd)

# A sweep file of the host goes into OUT, where the orchestrator's container sees it.
case "$SWEEP" in
    *.toml)
        if [ "$(cd "$(dirname "$SWEEP")" && pwd)" != "$OUT" ]; then cp "$SWEEP" "$OUT/"; fi
        SWEEP=/data/$(basename "$SWEEP") ;;
esac
NAME=$(basename "$SWEEP" .toml)

GAZELAB_UID=$(id -u)
GAZELAB_GID=$(id -g)
export GAZELAB_UID GAZELAB_GID GAZELAB_SECRETS=$SECRETS GAZELAB_OUT=$OUT GAZELAB_SWEEP=$SWEEP \
       GAZELAB_SWEEP_ARGS="${EXTRA[*]:-}" GAZELAB_IMAGE=$IMAGE
compose() { "${DC[@]}" -f "$HERE/compose.yaml" -p "$PROJECT" "$@"; }

# 3. Up, and 4. down however this ends (the store keeps every trial stored so far).
trap 'compose down -v --remove-orphans >/dev/null 2>&1 || true' EXIT
echo "sweep.sh: sweep $SWEEP, $SETS trial(s) at once, store $OUT/$NAME.db (${DC[*]}, project $PROJECT)"
compose up -d --scale sim="$SETS" --scale perception="$SETS" --scale memory="$SETS" --scale gaze="$SETS" \
    --scale arm-left="$SETS" --scale arm-right="$SETS"
ORCH=$(compose ps -q orchestrator)
[ -n "$ORCH" ] || die "the orchestrator's container did not start"
compose logs -f --no-color orchestrator &
LOGS=$!
RC=$(docker wait "$ORCH")
sleep 1
kill "$LOGS" 2>/dev/null || true
wait "$LOGS" 2>/dev/null || true
if [ "$RC" != 0 ]; then
    compose logs --no-color --tail 20 router >&2 || true
    die "the orchestrator exited with status $RC (its log above); the trials stored so far are in $OUT/$NAME.db"
fi
echo "sweep.sh: done: $OUT/$NAME.db, report $OUT/$NAME-report/report.html"
