# syntax=docker/dockerfile:1
# One image for the API, the Dask scheduler and the Dask workers (docker-compose.yml).

# The browser app, built with the same npm commands as `make install` (tests/deploy checks).
FROM node:20-slim AS frontend
WORKDIR /src
COPY frontend/package.json frontend/package-lock.json ./frontend/
RUN --mount=type=cache,target=/root/.npm npm ci --prefix frontend --no-audit --no-fund
COPY frontend ./frontend
RUN npm run build --prefix frontend

FROM python:3.11-slim AS builder
ENV PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /src
COPY pyproject.toml README.md ./
COPY app ./app
RUN --mount=type=cache,target=/root/.cache/pip pip install .

FROM python:3.11-slim AS runtime
# libgomp1: numba's OpenMP threading layer, which the level-set solver runs on.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 10001 --user-group driftnav \
    && install -d -o driftnav -g driftnav /data
COPY --from=builder /opt/venv /opt/venv
# The migrations live beside the package, not in it; serve runs them at start.
COPY migrations /opt/driftnav/migrations
# The built browser app, served at / (DRIFTNAV_FRONTEND_DIR).
COPY --from=frontend /src/frontend/dist /opt/driftnav/frontend
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    DRIFTNAV_MIGRATIONS_DIR=/opt/driftnav/migrations \
    DRIFTNAV_FRONTEND_DIR=/opt/driftnav/frontend \
    NUMBA_CACHE_DIR=/home/driftnav/.cache/numba \
    DRIFTNAV_DATA_DIR=/data \
    DRIFTNAV_HOST=0.0.0.0 \
    DRIFTNAV_PORT=8000
VOLUME /data
USER driftnav
WORKDIR /home/driftnav
# The solvers' kernels compiled into NUMBA_CACHE_DIR once, not by each solver process at its
# first solve (numba compiles again, by itself, on a host whose CPU differs from the builder's).
RUN driftnav compile
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/v1/health' % os.environ.get('DRIFTNAV_PORT', '8000'), timeout=4)"]
CMD ["driftnav", "serve"]
