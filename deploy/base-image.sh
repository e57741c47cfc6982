#!/usr/bin/env bash
# Build the base image gazelab-base:bookworm by the project's own means (issue 10): debootstrap a
# minimal Debian bookworm into a temporary folder and `docker import` it. For engines that reach
# no image registry; where `docker pull python:3.11-slim` works, deploy/Dockerfile's default base
# needs none of this.
#
# The root file system holds only what a trial needs at run time:
#   python3, python3-venv   bookworm's Python 3.11 and its venv module (the image's venv)
#   libx11-6                pysapien links libX11 even when only CPU PhysX is used (no renderer)
# Everything else (numpy, sapien, ...) comes as wheels from deploy/build.sh's wheelhouse.
#
# Usage: deploy/base-image.sh [--force] [--tag NAME:TAG]
#   --force  rebuild even if the image exists (the default is to do nothing then)
# Environment: DEBIAN_MIRROR (default http://deb.debian.org/debian), TMPDIR (where the root goes).
# Needs root (debootstrap chroots and creates device nodes), debootstrap and a Docker engine.
set -euo pipefail

TAG=gazelab-base:bookworm
FORCE=0
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
PACKAGES=python3,python3-venv,libx11-6

die() { echo "base-image.sh: $*" >&2; exit 1; }
usage() { echo "base-image.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --force) FORCE=1 ;;
        --tag) [ $# -ge 2 ] || usage "--tag needs NAME:TAG"; TAG=$2; shift ;;
        -h|--help) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) usage "unknown argument '$1' (try --help)" ;;
    esac
    shift
done

command -v docker >/dev/null 2>&1 || die "docker is not installed (the Docker CLI is needed to import the image)"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer ('docker info' fails): is dockerd running, may this user use it?"

if [ "$FORCE" = 0 ] && docker image inspect "$TAG" >/dev/null 2>&1; then
    echo "base-image.sh: $TAG exists, nothing to do (--force rebuilds it)"
    exit 0
fi

[ "$(id -u)" = 0 ] || die "must run as root (debootstrap chroots and creates device nodes); try: sudo $0"
command -v debootstrap >/dev/null 2>&1 || die "debootstrap is not installed; on Debian/Ubuntu: apt-get install -y debootstrap"

ROOT=$(mktemp -d "${TMPDIR:-/var/tmp}/gazelab-base.XXXXXX")
cleanup() {
    # debootstrap can leave /proc or /sys mounted in the target when it fails half-way.
    for m in proc sys dev/pts dev; do
        mountpoint -q "$ROOT/$m" 2>/dev/null && umount -l "$ROOT/$m" || true
    done
    rm -rf --one-file-system "$ROOT"
}
trap cleanup EXIT

echo "base-image.sh: debootstrap bookworm ($PACKAGES) from $MIRROR into $ROOT"
if ! debootstrap --variant=minbase --include="$PACKAGES" bookworm "$ROOT" "$MIRROR" >"$ROOT.log" 2>&1; then
    tail -n 20 "$ROOT.log" >&2
    rm -f "$ROOT.log"
    die "debootstrap failed (full log above); is $MIRROR reachable?"
fi
rm -f "$ROOT.log"

# Smaller image: no package lists, caches, documentation or locales (apt-get update restores lists).
chroot "$ROOT" apt-get clean
rm -rf "$ROOT"/var/lib/apt/lists/* "$ROOT"/var/cache/apt/*.bin "$ROOT"/usr/share/doc/* \
       "$ROOT"/usr/share/man/* "$ROOT"/usr/share/locale/* "$ROOT"/tmp/* "$ROOT"/var/log/*.log
chroot "$ROOT" python3 -c 'import venv, sqlite3, ensurepip' \
    || die "the root file system has no working python3 with venv and sqlite3"

echo "base-image.sh: importing as $TAG"
tar -C "$ROOT" --numeric-owner -c . | docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' \
    --change 'CMD ["/bin/bash"]' \
    --message "debootstrap --variant=minbase --include=$PACKAGES bookworm ($MIRROR)" \
    - "$TAG" >/dev/null
echo "base-image.sh: built $TAG ($(docker image inspect -f '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}'))"
