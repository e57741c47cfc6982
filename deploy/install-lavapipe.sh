#!/usr/bin/env bash
# Install lavapipe, Mesa's Vulkan software rasteriser, so that SAPIEN renders camera images on
# the CPU (`gazelab trial --frames images`). SAPIEN 3's renderer wants a newer Mesa than Debian
# bookworm's own 22.3; Mesa 25's lavapipe from bookworm-backports works (tested). The script adds
# bookworm-backports (if no apt source names it yet) and installs mesa-vulkan-drivers (and the
# Vulkan loader, libvulkan1) from it.
#
# Usage: deploy/install-lavapipe.sh [--check]
#   --check   install nothing: exit 0 if a Vulkan device is there for SAPIEN, 1 if not
# Idempotent: a second run finds the source and the packages in place and changes nothing.
# Needs root (apt-get), on Debian 12 (bookworm). Detection frames (the default) need none of this.
set -euo pipefail

SRC=/etc/apt/sources.list.d/bookworm-backports.sources
HERE=$(cd "$(dirname "$0")" && pwd)
PY=${PY:-$(dirname "$HERE")/.venv/bin/python}

die() { echo "install-lavapipe.sh: $*" >&2; exit 1; }

check() {
    # the same probe the tests use: can SAPIEN make its render device?
    [ -x "$PY" ] || die "no project Python at $PY (run 'make setup' first, or set PY)"
    "$PY" -c 'from robots.sapien_sim.render import vulkan_problem; import sys; p = vulkan_problem(); print(p or "Vulkan: SAPIEN can render on this machine"); sys.exit(1 if p else 0)'
}

case "${1:-}" in
    --check) check; exit $? ;;
    -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    "") ;;
    *) echo "install-lavapipe.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
esac

[ "$(id -u)" = 0 ] || die "needs root to run apt-get: run it as root (sudo $0)"
command -v apt-get >/dev/null || die "apt-get not found: this script is for Debian 12 (bookworm); elsewhere install Mesa >= 24's mesa-vulkan-drivers (lavapipe) by hand"
. /etc/os-release
[ "${VERSION_CODENAME:-}" = bookworm ] || die "this is ${PRETTY_NAME:-an unknown system}, not Debian bookworm; install Mesa >= 24's Vulkan drivers (lavapipe) by hand"

if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    echo "install-lavapipe.sh: adding bookworm-backports as $SRC"
    cat > "$SRC" <<'SOURCES'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SOURCES
    apt-get update -qq
elif ! apt-cache policy mesa-vulkan-drivers | grep -q bookworm-backports; then
    apt-get update -qq
fi

installed=$(dpkg-query -W -f '${Status} ${Version}' mesa-vulkan-drivers 2>/dev/null || true)
candidate=$(apt-cache policy -t bookworm-backports mesa-vulkan-drivers | awk '/Candidate:/ {print $2}')
if [ "$installed" = "install ok installed $candidate" ]; then
    echo "install-lavapipe.sh: mesa-vulkan-drivers $candidate (bookworm-backports) already installed"
else
    echo "install-lavapipe.sh: installing mesa-vulkan-drivers $candidate from bookworm-backports"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1
fi
ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || die "lavapipe's ICD file is missing from /usr/share/vulkan/icd.d/ after the install"
[ -x "$PY" ] && check || echo "install-lavapipe.sh: installed; run 'make setup' then '$0 --check' to test SAPIEN's renderer"
