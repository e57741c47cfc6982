# gazelab's image (issue 10): the project and its pinned dependencies in a venv, installed with
# no network from the wheelhouse that deploy/build.sh downloads on the host; the entrypoint is the
# `gazelab` console script. Build it with deploy/build.sh, which also makes the build context
# (wheels/, requirements.lock, src/). The base is a build argument: the stock Python 3.11 slim
# image by default, or the debootstrapped gazelab-base:bookworm of deploy/base-image.sh where
# no registry is reachable (deploy/build.sh passes --build-arg BASE=gazelab-base:bookworm).
# Plain Dockerfile syntax: the legacy builder and BuildKit both build it.
ARG BASE=python:3.11-slim

# Three stages, so that a change to the sources rebuilds only small layers (each layer over the
# 1.1 GB venv costs tens of seconds on a copy-on-write driver): `deps` installs the lock (cached
# while the lock and the wheelhouse stay the same), `wheel` builds gazelab's own wheel on the
# bare base, and the image copies the venv, then installs that one wheel into it, last.
FROM ${BASE} AS deps
ENV PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1
RUN python3 -m venv /opt/gazelab
COPY wheels /wheels
COPY requirements.lock /wheels/
# --no-deps: the lock is complete, and it has opencv-python-headless where sapien asks for
# opencv-python (the GUI build, which needs libGL); both provide cv2, only the headless one is in.
RUN /opt/gazelab/bin/pip install --no-index --find-links /wheels --no-deps -r /wheels/requirements.lock

FROM ${BASE} AS wheel
ENV PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1
COPY wheels /wheels
COPY src /src
# Build isolation takes setuptools and wheel from the wheelhouse as well.
RUN python3 -m venv /build && /build/bin/pip wheel --no-index --find-links /wheels --no-deps -w /dist /src

FROM ${BASE}
# pysapien links libX11 even for CPU physics: debootstrap's base has it; the stock slim image not.
RUN if ! ldconfig -p | grep -q 'libX11\.so\.6'; then \
        apt-get update && apt-get install -y --no-install-recommends libx11-6 \
        && rm -rf /var/lib/apt/lists/*; \
    fi
ARG LOCK_SHA=unknown
LABEL org.gazelab.lock-sha256=${LOCK_SHA}
ENV PATH=/opt/gazelab/bin:$PATH VIRTUAL_ENV=/opt/gazelab PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 MPLCONFIGDIR=/tmp/matplotlib NUMBA_CACHE_DIR=/tmp/numba \
    PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
# The results store and reports go here: bind-mount a host folder on /data to keep them.
WORKDIR /data
ENTRYPOINT ["gazelab"]
CMD ["--help"]
COPY --from=deps /opt/gazelab /opt/gazelab
COPY --from=wheel /dist /dist
RUN /opt/gazelab/bin/pip install --no-index --no-deps /dist/*.whl && rm -rf /dist \
 && /opt/gazelab/bin/python -c "import importlib.metadata as m, cv2; \
from orchestrator import cli; \
m.distribution('opencv-python-headless'); \
assert not any(d.metadata['Name'] == 'opencv-python' for d in m.distributions()), 'opencv-python is installed'"
