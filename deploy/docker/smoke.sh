#!/usr/bin/env bash
# Build the TremorLab image, run it, and check what docs/deployment.md promises about it:
# the image refuses to start without a session secret; the health check turns healthy; GET
# /health answers 200; the server runs as uid 10001 (in dialout); the dashboard is served at /;
# /data is a volume holding the SQLite database (migrated); `tremorlab demo` renders a report
# into it; the CLI's token opens the API; a live session's reader runs normally in the
# container and says why (no real-time permission), and with --ulimit rtprio=11 uid 10001 may
# run a thread under SCHED_FIFO 10 and 11; and a serial device passed into the container is
# listed (tremorlab devices, /api/v1/live/sources) and usable by the non-root user with
# --group-add (a pty pair from socat stands in for the device).
#
#   deploy/docker/smoke.sh                # official base images (needs Docker Hub)
#   deploy/docker/smoke.sh --local-base   # the stand-ins of deploy/docker/local-base-images.sh
#
# Options (or environment):
#   --local-base   (SMOKE_LOCAL_BASE=1)  build FROM tremorlab-local/python:3.11-slim-bookworm and
#                                        tremorlab-local/node:20-bookworm-slim; PYTHON_IMAGE and
#                                        NODE_IMAGE pick other images
#   --no-cache     (SMOKE_NO_CACHE=1)    docker build --no-cache (the build time of a cold build)
#   --no-build     (SMOKE_NO_BUILD=1)    check an image built before
#   --no-device    (SMOKE_DEVICE=0)      skip the serial device checks (they need socat and root)
#   --tag TAG      (SMOKE_TAG)           image tag (tremorlab:smoke); the image is kept
#   --port PORT    (SMOKE_PORT)          host port (8000, or a free one if 8000 is taken)
#
# The engine here runs with --bridge=none, so both the build and the container use the host's
# network (--network host). Everything it starts (containers, the volume, socat) is removed at
# the end; the image is kept. Exit status: 0 when every check passed, 1 otherwise.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/../.."

LOCAL_BASE=${SMOKE_LOCAL_BASE:-0}
NO_CACHE=${SMOKE_NO_CACHE:-0}
NO_BUILD=${SMOKE_NO_BUILD:-0}
DEVICE=${SMOKE_DEVICE:-1}
TAG=${SMOKE_TAG:-tremorlab:smoke}
PORT=${SMOKE_PORT:-}
HEALTHY_TIMEOUT_S=${SMOKE_HEALTHY_TIMEOUT_S:-180}

while (($#)); do
    case $1 in
        --local-base) LOCAL_BASE=1 ;;
        --no-cache) NO_CACHE=1 ;;
        --no-build) NO_BUILD=1 ;;
        --no-device) DEVICE=0 ;;
        --tag) TAG=$2; shift ;;
        --port) PORT=$2; shift ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "smoke.sh: unknown option $1 (--help)" >&2; exit 2 ;;
    esac
    shift
done

RUN_ID="tremorlab-smoke-$$"
CONTAINER="$RUN_ID"
VOLUME="$RUN_ID-data"
WORK=$(mktemp -d "/tmp/$RUN_ID.XXXX")
SOCAT_PID=""
FAILURES=0
declare -a SUMMARY=()

note() { printf '      %s\n' "$*"; }
result() {  # result PASS|FAIL|INFO name detail
    printf '%-4s  %-34s %s\n' "$1" "$2" "$3"
    SUMMARY+=("$1  $2  $3")
    if [[ $1 == FAIL ]]; then FAILURES=$((FAILURES + 1)); fi
    return 0
}
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

cleanup() {
    local rc=$?
    set +e
    if ((FAILURES)) && docker container inspect "$CONTAINER" >/dev/null 2>&1; then
        echo "--- docker logs $CONTAINER (last 40 lines) ---"
        docker logs --tail 40 "$CONTAINER" 2>&1
    fi
    docker rm -f "$CONTAINER" "$CONTAINER-nosecret" "$CONTAINER-dev" "$CONTAINER-nogroup" "$CONTAINER-rt" >/dev/null 2>&1
    docker volume rm -f "$VOLUME" >/dev/null 2>&1
    if [[ -n $SOCAT_PID ]]; then kill "$SOCAT_PID" 2>/dev/null; wait "$SOCAT_PID" 2>/dev/null; fi
    rm -rf "$WORK"
    exit "$rc"
}
trap cleanup EXIT

command -v docker >/dev/null || { echo "smoke.sh: docker is not installed" >&2; exit 1; }
docker info >/dev/null 2>&1 || { echo "smoke.sh: the Docker engine does not answer" >&2; exit 1; }

# --- build -----------------------------------------------------------------------------------
BUILD_ARGS=()
if [[ $LOCAL_BASE == 1 ]]; then
    PYTHON_IMAGE=${PYTHON_IMAGE:-tremorlab-local/python:3.11-slim-bookworm}
    NODE_IMAGE=${NODE_IMAGE:-tremorlab-local/node:20-bookworm-slim}
fi
for arg in PYTHON_IMAGE NODE_IMAGE; do
    if [[ -n ${!arg:-} ]]; then
        docker image inspect "${!arg}" >/dev/null 2>&1 || {
            echo "smoke.sh: no local image ${!arg}: run deploy/docker/local-base-images.sh" >&2
            exit 1
        }
        BUILD_ARGS+=(--build-arg "$arg=${!arg}")
    fi
done
[[ $NO_CACHE == 1 ]] && BUILD_ARGS+=(--no-cache)

echo "== TremorLab image smoke test: $TAG (engine $(docker version --format '{{.Server.Version}}'))"
if [[ $NO_BUILD == 1 ]]; then
    result INFO "build" "skipped (--no-build)"
else
    echo "   docker build --network host --force-rm ${BUILD_ARGS[*]} -t $TAG ."
    t0=$(now)
    # --force-rm: a failed step leaves no container behind (the legacy builder keeps it otherwise)
    if docker build --network host --force-rm "${BUILD_ARGS[@]}" -t "$TAG" . >"$WORK/build.log" 2>&1; then
        BUILD_S=$(elapsed "$t0" "$(now)")
        cache=$([[ $NO_CACHE == 1 ]] && echo "no cache" || echo "layer cache allowed")
        result PASS "build" "${BUILD_S} s ($cache; $(grep -c -- '---> Using cache' "$WORK/build.log" || true) cached steps)"
    else
        result FAIL "build" "after $(elapsed "$t0" "$(now)") s; last lines of the log:"
        tail -30 "$WORK/build.log"
        exit 1
    fi
fi
docker image inspect "$TAG" >/dev/null 2>&1 || { result FAIL "image" "no image $TAG"; exit 1; }
SIZE_B=$(docker image inspect --format '{{.Size}}' "$TAG")
result INFO "image size" "$(awk -v b="$SIZE_B" 'BEGIN { printf "%.1f MB (%.1f MiB, %d bytes)", b / 1e6, b / 1048576, b }')"
if [[ $NO_BUILD != 1 ]]; then
    result INFO "base images" "python: ${PYTHON_IMAGE:-Dockerfile default}; node: ${NODE_IMAGE:-Dockerfile default}"
fi

# --- the image refuses to start without a session secret -------------------------------------
if out=$(timeout 60 docker run --rm --name "$CONTAINER-nosecret" --network none "$TAG" 2>&1); then
    result FAIL "refuses a missing secret" "the server started without TREMORLAB_SESSION_SECRET"
elif grep -q "TREMORLAB_SESSION_SECRET" <<<"$out"; then
    result PASS "refuses a missing secret" "exits: $(grep -m1 TREMORLAB_SESSION_SECRET <<<"$out" | cut -c1-90)"
else
    result FAIL "refuses a missing secret" "exited without naming the secret: $(tail -1 <<<"$out")"
fi

# --- a pseudo-terminal pair standing in for a serial device ----------------------------------
# A real adapter (/dev/ttyUSB0: root:dialout 0660) is simulated by one end of a pty pair, given
# a group the container's user is not in (tty, gid 5) so that --group-add is what grants it.
DEV_ARGS=()
if [[ $DEVICE == 1 ]]; then
    if [[ $EUID -ne 0 ]] || ! command -v socat >/dev/null; then
        result INFO "device" "skipped: needs root and socat (apt-get install socat)"
        DEVICE=0
    else
        socat -d -d "pty,raw,echo=0,link=$WORK/dev-in" "pty,raw,echo=0,link=$WORK/dev-host" \
            2>"$WORK/socat.log" &
        SOCAT_PID=$!
        for _ in $(seq 50); do [[ -e $WORK/dev-in && -e $WORK/dev-host ]] && break; sleep 0.1; done
        PTY_IN=$(readlink -f "$WORK/dev-in")
        PTY_HOST=$(readlink -f "$WORK/dev-host")
        chgrp tty "$PTY_IN" && chmod 0660 "$PTY_IN"
        DEV_GID=$(stat -c %g "$PTY_IN")
        note "device: $PTY_IN (gid $DEV_GID, mode $(stat -c %a "$PTY_IN")) as /dev/ttyUSB0; other end $PTY_HOST"
        DEV_ARGS=(--device "$PTY_IN:/dev/ttyUSB0" --group-add "$DEV_GID")
    fi
fi

# --- run ------------------------------------------------------------------------------------
port_busy() { [[ -n $(ss -Hltn "sport = :$1" 2>/dev/null) ]]; }
if [[ -z $PORT ]]; then
    PORT=8000
    while port_busy "$PORT"; do PORT=$((PORT + 1)); done
elif port_busy "$PORT"; then
    echo "smoke.sh: port $PORT is taken" >&2
    exit 1
fi
RUN_ARGS=(-d --name "$CONTAINER" --network host -v "$VOLUME:/data"
    -e "TREMORLAB_SESSION_SECRET=$(openssl rand -hex 32)"
    # host network: the 3D arm's viser server takes any free port, not 8081 of the machine
    -e TREMORLAB_VISER_PORT=0)
CMD_ARGS=()
if [[ $PORT != 8000 ]]; then
    # The image's CMD and HEALTHCHECK use port 8000 inside the container's network, which is the
    # host's here: run the same command and the same health check on the free port instead.
    health=$(docker image inspect --format '{{index .Config.Healthcheck.Test 3}}' "$TAG")
    RUN_ARGS+=(--health-cmd "python -c \"${health//127.0.0.1:8000/127.0.0.1:$PORT}\""
        --health-interval 30s --health-timeout 5s --health-start-period 30s --health-retries 3)
    CMD_ARGS=(tremorlab serve --host 0.0.0.0 --port "$PORT")
    note "port $PORT instead of 8000 (taken, or --port): the image's command and health check moved to it"
fi
docker volume create "$VOLUME" >/dev/null
t_start=$(now)
docker run "${RUN_ARGS[@]}" "${DEV_ARGS[@]}" "$TAG" "${CMD_ARGS[@]}" >/dev/null
URL="http://127.0.0.1:$PORT"
note "docker run --network host -v $VOLUME:/data -e TREMORLAB_SESSION_SECRET=... ${DEV_ARGS[*]} $TAG ${CMD_ARGS[*]}"

# --- wait for the first 200 from /health, then for Docker's health check to say healthy ----------
READY_S="" HEALTHY_S="" status=""
deadline=$(($(date +%s) + HEALTHY_TIMEOUT_S))
while (($(date +%s) < deadline)); do
    running=$(docker inspect --format '{{.State.Running}}' "$CONTAINER" 2>/dev/null || echo false)
    [[ $running == true ]] || break
    if [[ -z $READY_S ]] && curl -fsS -o /dev/null --max-time 2 "$URL/health" 2>/dev/null; then
        READY_S=$(elapsed "$t_start" "$(now)")
    fi
    status=$(docker inspect --format '{{.State.Health.Status}}' "$CONTAINER")
    if [[ $status == healthy ]]; then HEALTHY_S=$(elapsed "$t_start" "$(now)"); break; fi
    [[ $status == unhealthy ]] && break
    sleep 0.5
done
if [[ -n $HEALTHY_S ]]; then
    result PASS "health check: healthy" "after ${HEALTHY_S} s (first GET /health 200 after ${READY_S:-?} s; the first probe runs one --interval, 30 s, after start)"
else
    result FAIL "health check: healthy" "status '${status:-none}' (running: ${running:-?}) after $(elapsed "$t_start" "$(now)") s"
    exit 1
fi

# --- the checks -----------------------------------------------------------------------------
code=$(curl -sS -o "$WORK/health.json" -w '%{http_code}' --max-time 5 "$URL/health" || true)
if [[ $code == 200 ]]; then
    result PASS "GET /health = 200" "$(cat "$WORK/health.json")"
else
    result FAIL "GET /health = 200" "HTTP $code"
fi

uid=$(docker exec "$CONTAINER" id -u)
pid1=$(docker exec "$CONTAINER" awk '/^Uid:/ { print $2 }' /proc/1/status)
groups=$(docker exec "$CONTAINER" id -Gn)
if [[ $uid == 10001 && $pid1 == 10001 ]]; then
    result PASS "runs as uid 10001" "docker exec id -u: $uid; server (pid 1) uid: $pid1; groups: $groups"
else
    result FAIL "runs as uid 10001" "docker exec id -u: $uid; server (pid 1) uid: $pid1"
fi
if grep -qw dialout <<<"$groups"; then
    result PASS "user in dialout" "$groups"
else
    result FAIL "user in dialout" "$groups"
fi

code=$(curl -sS -D "$WORK/index.headers" -o "$WORK/index.html" -w '%{http_code}' --max-time 5 "$URL/" || true)
asset=$(grep -o '/assets/[^"]*\.js' "$WORK/index.html" | head -1 || true)
if [[ $code == 200 ]] && grep -q '<div id="app">' "$WORK/index.html" && [[ -n $asset ]] \
    && ! grep -q "not built" "$WORK/index.html"; then
    acode=$(curl -sS -o /dev/null -w '%{http_code}' --max-time 5 "$URL$asset" || true)
    if [[ $acode == 200 ]]; then
        result PASS "dashboard at /" "index.html (200, $(wc -c <"$WORK/index.html") bytes); $asset: $acode"
    else
        result FAIL "dashboard at /" "index.html 200 but $asset: $acode"
    fi
else
    result FAIL "dashboard at /" "HTTP $code: $(tr -s '\n' ' ' <"$WORK/index.html" | cut -c1-120)"
fi

mount=$(docker inspect --format '{{range .Mounts}}{{if eq .Destination "/data"}}{{.Type}} {{.Name}}{{end}}{{end}}' "$CONTAINER")
declared=$(docker image inspect --format '{{json .Config.Volumes}}' "$TAG")
if [[ $mount == "volume $VOLUME" && $declared == *'"/data"'* ]]; then
    result PASS "/data is a volume" "image VOLUME $declared; mounted: $mount"
else
    result FAIL "/data is a volume" "image VOLUME $declared; mounted: '$mount'"
fi

db_py='
import os, sqlite3
st = os.stat("/data/tremorlab.db")
con = sqlite3.connect("file:/data/tremorlab.db?mode=ro", uri=True)
version = con.execute("select version_num from alembic_version").fetchone()[0]
tables = con.execute("select count(*) from sqlite_master where type = '"'table'"'").fetchone()[0]
files = " ".join(sorted(n for n in os.listdir("/data") if n.startswith("tremorlab.db")))
print(f"{st.st_size} bytes, owner uid {st.st_uid}, alembic {version}, {tables} tables ({files})")
'
if db=$(docker exec "$CONTAINER" python -c "$db_py" 2>&1); then
    result PASS "SQLite database in /data" "/data/tremorlab.db: $db"
else
    result FAIL "SQLite database in /data" "$(tail -1 <<<"$db")"
fi

# A report rendered by the unprivileged user into the volume (matplotlib, the EDF reader).
t0=$(now)
if demo=$(docker exec "$CONTAINER" tremorlab demo 2>&1) \
    && docker exec "$CONTAINER" test -s /data/examples/paper_shaped_report.html; then
    result PASS "tremorlab demo (report)" "$(elapsed "$t0" "$(now)") s: $(grep -m1 '^Dominant' <<<"$demo" | cut -c1-80)"
else
    result FAIL "tremorlab demo (report)" "$(tail -1 <<<"$demo")"
fi

# The API with a token made by the CLI in the container (the CLI shares the server's database).
token=$(printf '%s\n' "$(openssl rand -hex 16)" \
    | docker exec -i "$CONTAINER" tremorlab users create smoke-admin --role admin --password-stdin >/dev/null 2>&1 \
    && docker exec "$CONTAINER" tremorlab tokens create --user smoke-admin --label smoke 2>/dev/null) || token=""
code=$(curl -sS -o "$WORK/sources.json" -w '%{http_code}' --max-time 10 \
    -H "Authorization: Bearer $token" "$URL/api/v1/live/sources" || true)
if [[ -n $token && $code == 200 ]]; then
    result PASS "API with a token" "GET /api/v1/live/sources: 200 $(tr -d '\n ' <"$WORK/sources.json" | cut -c1-90)"
else
    result FAIL "API with a token" "token: ${token:+made}${token:-none}; GET /api/v1/live/sources: $code"
fi

# --- real-time priority of a live session -------------------------------------------------------
# The container runs without real-time permission: a virtual-patient session's reader must run
# normally and say why. With --ulimit rtprio=11 (docs/deployment.md), uid 10001 may put a
# thread under SCHED_FIFO 10 and 11 (the reader and the stop paths).
api() {  # api METHOD PATH [JSON]
    curl -sS --max-time 60 -X "$1" -H "Authorization: Bearer $token" \
        -H 'Content-Type: application/json' ${3:+--data "$3"} "$URL/api/v1$2"
}
field() { python3 -c "import json, sys; print(json.load(sys.stdin)$1)" 2>/dev/null || true; }
patient=$(api POST /patients '{"code": "SMOKE-RT"}' | field '["id"]')
sid=$(api POST /live/sessions "{\"patient_id\": ${patient:-0}, \"source\": {\"kind\": \"virtual\", \"rate_hz\": 100}}" \
    | field '["session_id"]')
reader="" stops=""
if [[ -n $sid ]]; then
    api GET "/live/sessions/$sid" >"$WORK/live.json"
    reader=$(field '["scheduling"]["reader"]' <"$WORK/live.json")
    stops=$(field '["scheduling"]["stop_paths"]' <"$WORK/live.json")
    api POST "/live/sessions/$sid/stop" >/dev/null 2>&1 || true
fi
if [[ $stops == "normal (not permitted:"* && $reader == "normal (the stop paths could not"* ]]; then
    result PASS "live reader: normal, says why" "session $sid without rtprio: $reader"
else
    result FAIL "live reader: normal, says why" "session '${sid:-none}' reader '${reader:-?}' stop paths '${stops:-?}'"
fi
rt_py='from tremorlab.scheduling import make_current_thread_realtime as rt; print(rt(10), "/", rt(11))'
if granted=$(docker run --rm --name "$CONTAINER-rt" --network none --ulimit rtprio=11 "$TAG" \
    python -c "$rt_py" 2>&1); then
    if [[ $granted == "SCHED_FIFO 10 / SCHED_FIFO 11" ]]; then
        result PASS "real-time with --ulimit rtprio=11" "uid 10001: $granted"
    else
        result FAIL "real-time with --ulimit rtprio=11" "$granted"
    fi
else  # an engine without CAP_SYS_RESOURCE cannot raise the limit for its containers
    result INFO "real-time with --ulimit rtprio=11" "the engine could not start it: $(tail -1 <<<"$granted" | cut -c1-100)"
fi

# --- the serial device --------------------------------------------------------------------------
if [[ $DEVICE == 1 ]]; then
    listed=$(docker exec "$CONTAINER" tremorlab devices 2>&1 || true)
    if grep -q '^/dev/ttyUSB0' <<<"$listed"; then
        result PASS "device: tremorlab devices" "$(grep '^/dev/ttyUSB0' <<<"$listed" | tr -s ' ')"
    else
        result FAIL "device: tremorlab devices" "$(tr '\n' ' ' <<<"$listed")"
    fi
    if grep -q '"/dev/ttyUSB0"' "$WORK/sources.json"; then
        result PASS "device: in /api/v1/live/sources" "the server lists /dev/ttyUSB0"
    else
        result FAIL "device: in /api/v1/live/sources" "$(tr -d '\n' <"$WORK/sources.json" | cut -c1-120)"
    fi
    perm=$(docker exec "$CONTAINER" stat -c '%A gid %g' /dev/ttyUSB0)
    note "in the container: /dev/ttyUSB0 $perm; groups of uid 10001: $(docker exec "$CONTAINER" id -G)"
    # A pty slave opens only through its devpts file system; --device recreates the node on the
    # container's /dev (a tmpfs), so the kernel answers EIO however the permissions are. A real
    # adapter (ttyUSB, ttyACM) is an ordinary character device and has no such limit.
    open_py='import os, sys
try:
    os.close(os.open("/dev/ttyUSB0", os.O_RDWR | os.O_NOCTTY))
    print("opened")
except OSError as e:
    print(f"{type(e).__name__}: errno {e.errno} {e.strerror}"); sys.exit(1)'
    opened=$(docker exec "$CONTAINER" python -c "$open_py" 2>&1 || true)
    result INFO "device: open of the --device pty" "$opened (a pty only opens through devpts: see below)"

    # The same pty end bind-mounted (so it stays on devpts): the user of the image opens it as
    # the non-root user with the device's group added, and bytes go both ways.
    roundtrip_py='import serial
s = serial.Serial("/dev/ttyUSB0", 115200, timeout=5)
s.write(b"from-container\n"); s.flush()
line = s.readline()
print("opened as uid", __import__("os").getuid(), "read", line)
assert line == b"from-host\n", line'
    (timeout 15 head -c 15 "$PTY_HOST" >"$WORK/from-container"; printf 'from-host\n' >"$PTY_HOST") &
    reader=$!
    rt=$(docker run --rm --name "$CONTAINER-dev" --network none -v "$PTY_IN:/dev/ttyUSB0" \
        --group-add "$DEV_GID" "$TAG" python -c "$roundtrip_py" 2>&1) && rt_ok=1 || rt_ok=0
    wait "$reader" || true
    if ((rt_ok)) && [[ $(cat "$WORK/from-container") == from-container ]]; then
        result PASS "device: open + I/O as uid 10001" "--group-add $DEV_GID, pty bind-mounted: $rt; host read 'from-container'"
    else
        result FAIL "device: open + I/O as uid 10001" "$(tail -1 <<<"$rt"); host read '$(cat "$WORK/from-container")'"
    fi
    denied=$(docker run --rm --name "$CONTAINER-nogroup" --network none -v "$PTY_IN:/dev/ttyUSB0" \
        "$TAG" python -c "$open_py" 2>&1 || true)
    if [[ $denied == *"errno 13"* ]]; then
        result PASS "device: refused without --group-add" "$denied"
    else
        result FAIL "device: refused without --group-add" "$denied"
    fi
fi

echo
echo "== summary: $((${#SUMMARY[@]})) lines, $FAILURES failed"
((FAILURES == 0))
