# The voxevo image: the package installed with pip from this repository; its entry point is `voxevo`.
#
#   docker build -f deploy/Dockerfile -t voxevo .                      # from the repository root
#   docker run --rm -e VOXEVO_SERVER=http://head:8765 -e VOXEVO_TOKEN voxevo worker --processes 4
#
# Build arguments: PYTHON_VERSION (default 3.11, the oldest voxevo supports). Only the packages and
# what pip needs to build them are copied (deploy/Dockerfile.dockerignore keeps the rest out of the
# build context). The same image serves (`voxevo serve`) and works (`voxevo worker`, the default).
ARG PYTHON_VERSION=3.11
FROM python:${PYTHON_VERSION}-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /build
COPY pyproject.toml README.md ./
COPY engine ./engine
COPY evolution ./evolution
COPY server ./server
COPY worker ./worker
COPY voxevo ./voxevo
RUN pip install . && rm -rf /build

# Not root: a worker needs only to write its health file and Numba's cache, both under /tmp.
RUN useradd --uid 10001 --create-home voxevo
USER 10001
WORKDIR /home/voxevo
ENTRYPOINT ["voxevo"]
CMD ["worker"]
