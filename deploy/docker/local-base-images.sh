#!/usr/bin/env bash
# Local stand-ins for the Dockerfile's base images, for a machine with no Docker Hub access.
#
# The Dockerfile builds FROM node:<version>-bookworm-slim and python:3.11-slim-bookworm. Where
# registry-1.docker.io cannot be reached (no DNS, a closed network) those cannot be pulled, but
# Debian's apt mirrors can. This script
#
#   1. debootstraps a minimal Debian bookworm (--variant=minbase) into a folder and imports it
#      as <prefix>/debian:bookworm-minbase;
#   2. builds <prefix>/python:3.11-slim-bookworm from it: Debian's python3.11 with a virtual
#      environment at /usr/local, so that `python` and `pip` are /usr/local/bin/{python,pip} and
#      packages land in /usr/local/lib/python3.11/site-packages, as in the official image;
#   3. builds <prefix>/node:<major>-bookworm-slim from it with this machine's own node binary and
#      npm (bookworm's nodejs is 18, too old for Vite); the tag is node's real major version.
#
# The images are labelled as stand-ins (tremorlab.stand-in=true) and are not the official images:
# they are for checking the Dockerfile here, not for publishing. Build with them:
#
#   docker build --network host \
#     --build-arg PYTHON_IMAGE=tremorlab-local/python:3.11-slim-bookworm \
#     --build-arg NODE_IMAGE=tremorlab-local/node:20-bookworm-slim -t tremorlab .
#
# (deploy/docker/smoke.sh --local-base does that.) --network host: the daemon here runs with
# --bridge=none, so build containers need the host's network to reach apt and the registries.
#
# Needs root (debootstrap), docker, debootstrap (apt-get install debootstrap) and node/npm on
# PATH.
#
# A network that intercepts TLS (an egress proxy with its own certificate authority, as on the
# machine this was written on) made npm ci fail with "self-signed certificate in certificate
# chain". The CA certificates in EXTRA_CA_DIR (default
# /usr/local/share/ca-certificates, where update-ca-certificates takes local CAs from) are
# therefore copied into the stand-ins, where update-ca-certificates adds them to the system store
# that apt and Debian's pip use, and node is pointed at that store (NODE_EXTRA_CA_CERTS: node
# has its own list otherwise); EXTRA_CA_DIR= (empty) leaves them out. The images then trust this
# machine's egress CA: one more reason not to publish them.
#
# Settings (environment): DEBIAN_MIRROR (http://deb.debian.org/debian), ROOTFS_DIR
# (/var/tmp/tremorlab-bookworm-rootfs; kept for the next run, delete it to debootstrap again),
# IMAGE_PREFIX (tremorlab-local), REBUILD=1 to rebuild images that already exist.
set -euo pipefail

MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
ROOTFS_DIR=${ROOTFS_DIR:-/var/tmp/tremorlab-bookworm-rootfs}
PREFIX=${IMAGE_PREFIX:-tremorlab-local}
REBUILD=${REBUILD:-0}
EXTRA_CA_DIR=${EXTRA_CA_DIR-/usr/local/share/ca-certificates}
BASE_TAG="$PREFIX/debian:bookworm-minbase"
PYTHON_TAG="$PREFIX/python:3.11-slim-bookworm"

log() { printf '[local-base-images] %s\n' "$*" >&2; }
die() { log "error: $*"; exit 1; }
have_image() { [[ "$REBUILD" != 1 ]] && docker image inspect "$1" >/dev/null 2>&1; }

[[ $EUID -eq 0 ]] || die "run as root (debootstrap needs it)"
command -v docker >/dev/null || die "docker is not installed"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer (docker info)"

NODE_BIN=$(command -v node) || die "node is not on PATH (the Node stand-in copies it)"
NODE_BIN=$(readlink -f "$NODE_BIN")
NODE_VERSION=$("$NODE_BIN" --version)          # v20.20.2
NODE_MAJOR=${NODE_VERSION#v}; NODE_MAJOR=${NODE_MAJOR%%.*}
(( NODE_MAJOR >= 20 )) || die "node $NODE_VERSION is too old (Vite needs 20.19+)"
NPM_DIR=$(readlink -f "$(dirname "$(readlink -f "$(command -v npm)")")/..")   # .../node_modules/npm
[[ -f "$NPM_DIR/bin/npm-cli.js" ]] || die "cannot find npm's package directory (got $NPM_DIR)"
NODE_TAG="$PREFIX/node:${NODE_MAJOR}-bookworm-slim"

# --- 1. the minimal Debian root file system, imported as an image ----------------------------
if have_image "$BASE_TAG"; then
    log "$BASE_TAG exists (REBUILD=1 to remake it)"
else
    command -v debootstrap >/dev/null || die "debootstrap is missing: apt-get install debootstrap"
    # ROOTFS_DIR is edited and removed below as root: never the host's own root, and only a
    # tree this script made (it leaves a marker once debootstrap has succeeded).
    [[ -n $ROOTFS_DIR && $(readlink -m "$ROOTFS_DIR") != / ]] \
        || die "ROOTFS_DIR must be a folder of its own, not '$ROOTFS_DIR'"
    MARKER="$ROOTFS_DIR/.tremorlab-stand-in-rootfs"
    if [[ ! -f $MARKER ]]; then
        if [[ -e $ROOTFS_DIR ]]; then
            [[ -z $(ls -A "$ROOTFS_DIR") ]] \
                || die "$ROOTFS_DIR exists and was not made by this script: remove it yourself"
        fi
        log "debootstrap --variant=minbase bookworm $ROOTFS_DIR $MIRROR"
        debootstrap --variant=minbase bookworm "$ROOTFS_DIR" "$MIRROR"
        touch "$MARKER"
    fi
    # The suites the official images use (main, updates, security), and no caches in the image.
    rm -f "$ROOTFS_DIR/etc/apt/sources.list"
    cat > "$ROOTFS_DIR/etc/apt/sources.list.d/debian.sources" <<SOURCES
Types: deb
URIs: ${MIRROR}
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: ${MIRROR%/debian}/debian-security
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SOURCES
    # apt settings of the official debian images: no .deb files, package caches or translations
    # left behind by apt-get install in a layer.
    cat > "$ROOTFS_DIR/etc/apt/apt.conf.d/docker-clean" <<'APT'
DPkg::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
APT::Update::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
Dir::Cache::pkgcache "";
Dir::Cache::srcpkgcache "";
APT
    echo 'Acquire::Languages "none";' > "$ROOTFS_DIR/etc/apt/apt.conf.d/docker-no-languages"
    echo 'APT::AutoRemove::SuggestsImportant "false";' \
        > "$ROOTFS_DIR/etc/apt/apt.conf.d/docker-autoremove-suggests"
    rm -rf "$ROOTFS_DIR"/var/cache/apt/archives/*.deb "$ROOTFS_DIR"/var/cache/apt/*.bin \
        "$ROOTFS_DIR"/var/lib/apt/lists/*
    rm -f "$ROOTFS_DIR"/usr/local/share/ca-certificates/*.crt
    extra_cas=""
    if [[ -n $EXTRA_CA_DIR ]] && compgen -G "$EXTRA_CA_DIR/*.crt" >/dev/null; then
        mkdir -p "$ROOTFS_DIR/usr/local/share/ca-certificates"
        cp "$EXTRA_CA_DIR"/*.crt "$ROOTFS_DIR/usr/local/share/ca-certificates/"
        extra_cas=$(cd "$EXTRA_CA_DIR" && echo *.crt)
        log "extra CA certificates (trusted once ca-certificates is installed): $extra_cas"
    fi
    log "docker import -> $BASE_TAG"
    tar --numeric-owner --exclude=./.tremorlab-stand-in-rootfs -C "$ROOTFS_DIR" -c . | docker import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' \
        --change 'LABEL tremorlab.stand-in=true' \
        --change "LABEL tremorlab.extra-ca-certificates=\"$extra_cas\"" \
        --change 'CMD ["bash"]' \
        --message "debootstrap --variant=minbase bookworm $MIRROR" \
        - "$BASE_TAG" >/dev/null
fi

# --- 2. Python 3.11 (Debian's), python/pip on PATH from a venv at /usr/local -------------------
if have_image "$PYTHON_TAG"; then
    log "$PYTHON_TAG exists (REBUILD=1 to remake it)"
else
    log "docker build -> $PYTHON_TAG"
    docker build --network host --force-rm -t "$PYTHON_TAG" - <<DOCKERFILE
FROM $BASE_TAG
LABEL tremorlab.stand-in=true \
      org.opencontainers.image.description="Local stand-in for python:3.11-slim-bookworm (Debian bookworm python3.11 + venv at /usr/local); not the official image"
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3.11 python3.11-venv ca-certificates \
    && apt-get clean && rm -rf /var/lib/apt/lists/* \
    && python3.11 -m venv /usr/local \
    && /usr/local/bin/python -m pip --version \
    && /usr/local/bin/python -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version'
CMD ["python3"]
DOCKERFILE
fi

# --- 3. Node (this machine's binary and npm) ------------------------------------------------
if have_image "$NODE_TAG"; then
    log "$NODE_TAG exists (REBUILD=1 to remake it)"
else
    ctx=$(mktemp -d)
    trap 'rm -rf "$ctx"' EXIT
    cp "$NODE_BIN" "$ctx/node"
    cp -a "$NPM_DIR" "$ctx/npm"
    log "docker build -> $NODE_TAG (node $NODE_VERSION from $NODE_BIN, npm from $NPM_DIR)"
    docker build --network host --force-rm -t "$NODE_TAG" -f - "$ctx" <<DOCKERFILE
FROM $BASE_TAG
LABEL tremorlab.stand-in=true \
      org.opencontainers.image.description="Local stand-in for node:${NODE_MAJOR}-bookworm-slim (node $NODE_VERSION copied from the build machine); not the official image"
# ca-certificates: npm talks to the registry over HTTPS
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates \
    && apt-get clean && rm -rf /var/lib/apt/lists/*
COPY node /usr/local/bin/node
COPY npm /usr/local/lib/node_modules/npm
RUN ln -s ../lib/node_modules/npm/bin/npm-cli.js /usr/local/bin/npm \
    && ln -s ../lib/node_modules/npm/bin/npx-cli.js /usr/local/bin/npx \
    && test "\$(node --version)" = "$NODE_VERSION" \
    && npm --version
ENV NODE_VERSION=${NODE_VERSION#v} \
    NODE_EXTRA_CA_CERTS=/etc/ssl/certs/ca-certificates.crt
CMD ["node"]
DOCKERFILE
fi

log "ready:"
for tag in "$BASE_TAG" "$PYTHON_TAG" "$NODE_TAG"; do
    docker image inspect --format "  {{index .RepoTags 0}}  {{.Size}} bytes" "$tag" >&2
done
docker run --rm --network none "$PYTHON_TAG" sh -c 'printf "  python: %s %s, pip: %s\n" "$(command -v python)" "$(python --version)" "$(pip --version | cut -d" " -f1-2)"' >&2
docker run --rm --network none "$NODE_TAG" sh -c 'printf "  node: %s, npm: %s\n" "$(node --version)" "$(npm --version)"' >&2
echo "PYTHON_IMAGE=$PYTHON_TAG"
echo "NODE_IMAGE=$NODE_TAG"
