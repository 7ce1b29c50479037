# TremorLab server image: the dashboard built with Node, the Python package installed from a wheel
# into a slim image that runs as a non-root user. docs/deployment.md says how to run it (volume,
# PostgreSQL, serial devices, the production settings).
#
#   docker build -t tremorlab .
#   docker run -p 8000:8000 -p 8001:8001 -v tremorlab-data:/data \
#     -e TREMORLAB_SESSION_SECRET="$(openssl rand -hex 32)" tremorlab

# The base images. Where Docker Hub cannot be reached, point them at local stand-ins
# (deploy/docker/local-base-images.sh makes them; docs/deployment.md, "Checked on this machine").
ARG PYTHON_VERSION=3.11
ARG NODE_VERSION=22
ARG PYTHON_IMAGE=python:${PYTHON_VERSION}-slim-bookworm
ARG NODE_IMAGE=node:${NODE_VERSION}-bookworm-slim

# --- 1. the dashboard: frontend/ -> frontend/dist --------------------------------------------------
FROM ${NODE_IMAGE} AS frontend
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

# --- 2. the Python package as a wheel (build tools stay in this stage) ---------------------------
FROM ${PYTHON_IMAGE} AS wheel
WORKDIR /src
COPY pyproject.toml README.md ./
COPY backend/ backend/
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

# --- 3. the runtime ------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLCONFIGDIR=/tmp/matplotlib \
    TREMORLAB_ENVIRONMENT=production \
    TREMORLAB_DATA_DIR=/data \
    TREMORLAB_DASHBOARD_DIR=/app/frontend/dist
# A system user without a login shell; in the dialout group, which owns serial ports (a device
# passed with --device keeps the host's group id: see docs/deployment.md, --group-add).
RUN groupadd --system --gid 10001 tremorlab \
    && useradd --system --uid 10001 --gid tremorlab --groups dialout \
        --home-dir /data --no-create-home --shell /usr/sbin/nologin tremorlab \
    && mkdir -p /data \
    && chown tremorlab:tremorlab /data
COPY --from=wheel /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl \
    && rm -rf /wheels
WORKDIR /app
# TREMORLAB_DASHBOARD_DIR above points the server here (its default, frontend/dist of a source
# tree, does not exist in an installed package).
COPY --from=frontend /src/frontend/dist /app/frontend/dist
# sessions/: the SQLite database, recordings/ and reports/ (or only the files, with PostgreSQL)
VOLUME ["/data"]
USER 10001
EXPOSE 8000 8001
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4).status != 200)"]
CMD ["tremorlab", "serve", "--host", "0.0.0.0", "--port", "8000"]
