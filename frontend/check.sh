#!/bin/sh
# The dashboard's part of `make test` and `make run`:
#   check.sh deps    install the locked dependencies (npm ci) when package-lock.json changed
#   check.sh build   the same, then type-check and build frontend/dist (served by FastAPI at /)
#   check.sh unit    the Vitest unit tests
#   check.sh e2e     the Playwright end-to-end tests in Chromium against a real server
# A missing tool (Node.js 20.19+, npm, Chromium) is said in one line and that step is skipped
# (exit 0), so the Python tests still run; a failing step exits non-zero.
set -eu
cd "$(dirname "$0")"

say() { printf 'frontend: %s\n' "$*"; }
CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"

have_node() {
  if ! command -v node >/dev/null 2>&1; then
    say "skipped $1: Node.js is missing (install Node.js 20.19 or newer, with npm)"
    return 1
  fi
  if ! node -e 'const [a,b]=process.versions.node.split(".").map(Number); process.exit(a>20||(a===20&&b>=19)?0:1)'; then
    say "skipped $1: Node.js $(node --version) is too old (the dashboard needs 20.19 or newer)"
    return 1
  fi
  if ! command -v npm >/dev/null 2>&1; then
    say "skipped $1: npm is missing (install npm with Node.js)"
    return 1
  fi
  return 0
}

deps() {
  # npm ci gives exactly the locked versions; it runs again only when the lock file changed.
  stamp=node_modules/.ci-stamp
  if [ ! -f "$stamp" ] || [ package-lock.json -nt "$stamp" ] || [ package.json -nt "$stamp" ]; then
    npm ci --no-audit --no-fund --loglevel=error
    touch "$stamp"
  fi
}

case "${1:-}" in
  deps)
    have_node "the dashboard's dependencies" || exit 0
    deps
    ;;
  build)
    have_node "the dashboard build" || exit 0
    deps
    npm run --silent build
    ;;
  unit)
    have_node "the dashboard unit tests" || exit 0
    deps
    npx vitest run
    ;;
  e2e)
    have_node "the dashboard end-to-end tests" || exit 0
    if [ ! -x "$CHROMIUM" ]; then
      say "skipped the end-to-end tests: Chromium is missing at $CHROMIUM (apt-get install chromium, or set CHROMIUM=/path)"
      exit 0
    fi
    if [ ! -f dist/index.html ]; then
      say "the end-to-end tests need the built dashboard: run 'check.sh build' first"
      exit 1
    fi
    deps
    npx playwright test
    ;;
  *)
    echo "usage: $0 deps|build|unit|e2e" >&2
    exit 2
    ;;
esac
