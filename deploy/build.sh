#!/usr/bin/env bash
# Build the project image gazelab:latest with no network inside the build (issue 10):
#   1. the wheelhouse: every pinned package of deploy/requirements.lock (plus the project's build
#      backend) downloaded on the host as wheels for the image's Python (CPython 3.11) and
#      platform (manylinux, glibc <= 2.36, the engine's architecture) into deploy/wheelhouse/;
#      skipped when it already matches the lock;
#   2. the base image (deploy/base-image.sh: debootstrap + docker import), unless --base names
#      another one, e.g. python:3.11-slim where the engine can pull it;
#   3. gazelab:latest from deploy/Dockerfile, installed from the wheelhouse with --no-index.
#
# Usage: deploy/build.sh [--base IMAGE] [--tag NAME:TAG] [--force-base] [--relock]
#   --base IMAGE   the Dockerfile's BASE (default gazelab-base:bookworm, built here if missing)
#   --tag NAME:TAG the project image (default gazelab:latest)
#   --force-base   rebuild the base image even if it exists
#   --relock       first rewrite deploy/requirements.lock from the host's .venv (`make setup`):
#                  pip freeze --all minus gazelab and pip, opencv-python swapped for opencv-python-headless
# Environment: PY, the host Python whose pip downloads the wheels (default .venv/bin/python,
# else python3); pip's own settings (PIP_CERT, PIP_INDEX_URL) apply to the download.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(dirname "$HERE")
LOCK=$HERE/requirements.lock
WHEELS=$HERE/wheelhouse
BASE=gazelab-base:bookworm
TAG=gazelab:latest
FORCE_BASE=
RELOCK=0
# The image's interpreter: bookworm's python3 and python:3.11-slim are both CPython 3.11.
PYVER=3.11
GLIBC_MAX=36    # bookworm's glibc 2.36: no wheel may need a newer one
# pyproject.toml's [build-system]: pip builds gazelab itself in the image from these, offline.
BUILD_BACKEND=(setuptools==84.2.1 wheel==0.48.0)

die() { echo "build.sh: $*" >&2; exit 1; }
usage() { echo "build.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --base) [ $# -ge 2 ] || usage "--base needs an image name"; BASE=$2; shift ;;
        --tag) [ $# -ge 2 ] || usage "--tag needs NAME:TAG"; TAG=$2; shift ;;
        --force-base) FORCE_BASE=--force ;;
        --relock) RELOCK=1 ;;
        -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) usage "unknown argument '$1' (try --help)" ;;
    esac
    shift
done

PY=${PY:-$REPO/.venv/bin/python}
[ -x "$PY" ] || PY=$(command -v python3) || die "no host Python to run pip (set PY, or run 'make setup')"
command -v docker >/dev/null 2>&1 || die "docker is not installed"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer ('docker info' fails)"
ARCH=$(docker info -f '{{.Architecture}}')
case "$ARCH" in
    x86_64|aarch64) ;;
    *) die "engine architecture '$ARCH': the wheelhouse knows x86_64 and aarch64 only" ;;
esac

if [ "$RELOCK" = 1 ]; then
    [ -x "$REPO/.venv/bin/python" ] || die "--relock pins the host's .venv: run 'make setup' first"
    {
        echo "# Every package gazelab installs, pinned (issue 10): the image installs exactly these from"
        echo "# deploy/wheelhouse/ (deploy/build.sh), so a seed gives the same trial on the host and in a"
        echo "# container. Written by 'deploy/build.sh --relock' from the host's .venv (pip freeze minus"
        echo "# gazelab and pip; setuptools stays: sapien requires it). opencv-python is swapped for"
        echo "# opencv-python-headless (same version and cv2 module, no GUI and no libGL): sapien asks for"
        echo "# opencv-python, so install with --no-deps."
        "$REPO/.venv/bin/python" -m pip freeze --all --exclude-editable --exclude gazelab --exclude pip \
            | grep -v '^#' | sed 's/^opencv-python==/opencv-python-headless==/' | LC_ALL=C sort -f
    } > "$LOCK.new"
    mv "$LOCK.new" "$LOCK"
    echo "build.sh: wrote $LOCK ($(grep -cv '^#' "$LOCK") packages)"
fi
[ -f "$LOCK" ] || die "no $LOCK (deploy/build.sh --relock writes it from the host's .venv)"

# 1. The wheelhouse, for the image's interpreter and platform rather than the host's.
PLATFORMS=()
for v in $(seq 5 "$GLIBC_MAX"); do PLATFORMS+=(--platform "manylinux_2_${v}_${ARCH}"); done
PLATFORMS+=(--platform "manylinux2014_${ARCH}")
[ "$ARCH" = x86_64 ] && PLATFORMS+=(--platform manylinux2010_x86_64 --platform manylinux1_x86_64)
STAMP_WANT=$( { cat "$LOCK"; echo "${BUILD_BACKEND[*]} $PYVER $ARCH $GLIBC_MAX"; } | sha256sum | cut -c1-16)
if [ "$(cat "$WHEELS/.stamp" 2>/dev/null)" = "$STAMP_WANT" ]; then
    echo "build.sh: wheelhouse matches the lock ($(ls "$WHEELS"/*.whl | wc -l) wheels)"
else
    echo "build.sh: downloading the wheelhouse (CPython $PYVER, manylinux glibc <= 2.$GLIBC_MAX, $ARCH)"
    rm -rf "$WHEELS.new"
    mkdir -p "$WHEELS.new"
    download() {
        "$PY" -m pip download --quiet --no-deps --only-binary=:all: \
            --python-version "$PYVER" --implementation cp --abi "cp${PYVER/./}" "${PLATFORMS[@]}" \
            -d "$WHEELS.new" "$@" \
            || die "pip download failed (pip's message above; PIP_CERT=${PIP_CERT:-unset})"
    }
    # Two downloads: the lock's setuptools (the venv's) and the build backend's may differ.
    download -r "$LOCK"
    download "${BUILD_BACKEND[@]}"
    echo "$STAMP_WANT" > "$WHEELS.new/.stamp"
    rm -rf "$WHEELS"
    mv "$WHEELS.new" "$WHEELS"
    echo "build.sh: wheelhouse: $(ls "$WHEELS"/*.whl | wc -l) wheels, $(du -sh "$WHEELS" | cut -f1)"
fi

# 2. The base image.
if [ "$BASE" = gazelab-base:bookworm ]; then
    "$HERE/base-image.sh" $FORCE_BASE --tag "$BASE"
fi

# 3. The project image, from a small build context: the wheelhouse, the lock, the sources.
CTX=$HERE/.build-context
rm -rf "$CTX"
trap 'rm -rf "$CTX"' EXIT
mkdir -p "$CTX/src"
cp -al "$WHEELS" "$CTX/wheels" 2>/dev/null || cp -a "$WHEELS" "$CTX/wheels"
cp "$LOCK" "$HERE/Dockerfile" "$CTX/"
SOURCES=(pyproject.toml README.md protocol services robots orchestrator)
if git -C "$REPO" rev-parse --git-dir >/dev/null 2>&1; then
    # Tracked and new files, not ignored ones (__pycache__, *.db); the working tree as it is.
    (cd "$REPO" && git ls-files -z --cached --others --exclude-standard -- "${SOURCES[@]}" \
        | while IFS= read -r -d '' f; do [ -f "$f" ] && printf '%s\0' "$f"; done \
        | tar --null -T - -cf -) | tar -C "$CTX/src" -xf -
else
    (cd "$REPO" && tar --exclude=__pycache__ -cf - "${SOURCES[@]}") | tar -C "$CTX/src" -xf -
fi
echo "build.sh: building $TAG from $BASE"
if ! docker build --build-arg BASE="$BASE" \
        --build-arg LOCK_SHA="$(sha256sum "$LOCK" | cut -c1-16)" \
        -t "$TAG" "$CTX" >"$CTX.log" 2>&1; then
    tail -n 30 "$CTX.log" >&2
    rm -f "$CTX.log"
    die "docker build failed (the end of its log above)"
fi
rm -f "$CTX.log"
echo "build.sh: built $TAG ($(docker image inspect -f '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}'))"
