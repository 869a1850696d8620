#!/usr/bin/env bash
# A throw-away PostgreSQL and Redis on loopback, for the scale-out check (scripts/test-scaleout.sh) and
# benchmark (benchmarks/bench_procedure.py --scaleout). Two ways to use it:
#
#   . scripts/pg-redis.sh; if reason=$(pg_redis_missing); then ...; fi; pg_redis_start
#       sourced: pg_redis_start starts both and exports LESIONMAP_TEST_DATABASE_URL and
#       LESIONMAP_TEST_REDIS_URL; both are stopped when the sourcing shell exits (an EXIT trap).
#   bash scripts/pg-redis.sh COMMAND [ARG ...]
#       runs COMMAND with both up and those two variables set, then stops them; exits 2 with the
#       reason when PostgreSQL, redis-server or psycopg is missing.
#
# Needs Debian's `postgresql` and `redis-server` (scripts/setup.sh installs them when run as root) and
# psycopg (the `postgres` extra) in the active Python. PostgreSQL refuses to run as root, so as root
# the cluster runs as the `postgres` user.

pg_redis_missing() {
  # Prints why the servers cannot start and succeeds, or prints nothing and fails (all is there).
  pg_bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
  if [ -z "$pg_bin" ] || [ ! -x "$pg_bin/initdb" ] || ! command -v redis-server >/dev/null; then
    echo "needs Debian's postgresql and redis-server: apt-get install postgresql redis-server"; return 0
  fi
  if ! python -c "import psycopg" 2>/dev/null; then
    echo "psycopg is not installed: pip install -e '.[postgres]'"; return 0
  fi
  return 1
}

_pg_redis_free_port() { python -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

_pg_redis_cleanup() {
  [ -n "${_pg_started:-}" ] && "${_as_pg[@]}" "$pg_bin/pg_ctl" -D "$_pg_work/pg" -m fast -w stop >/dev/null 2>&1 || true
  [ -n "${_redis_pid:-}" ] && kill "$_redis_pid" 2>/dev/null && wait "$_redis_pid" 2>/dev/null || true
  [ -n "${_pg_work:-}" ] && rm -rf "$_pg_work"
  return 0
}

pg_redis_start() {
  [ -n "${pg_bin:-}" ] || pg_redis_missing >/dev/null || true
  _as_pg=()
  if [ "$(id -u)" = 0 ]; then
    id postgres >/dev/null 2>&1 || { echo "pg-redis: running as root needs the 'postgres' user" >&2; return 1; }
    _as_pg=(runuser -u postgres --)
  fi
  _pg_work=$(mktemp -d /tmp/lesionmap-pg-redis.XXXXXX)
  chmod 755 "$_pg_work"
  [ ${#_as_pg[@]} -gt 0 ] && chown postgres "$_pg_work"
  local pg_port redis_port
  pg_port=$(_pg_redis_free_port)
  redis_port=$(_pg_redis_free_port)
  _redis_pid=""
  _pg_started=""
  trap _pg_redis_cleanup EXIT

  # A test cluster: trust on loopback only, its socket in the work dir, and no fsync (nothing here
  # needs to survive a crash).
  "${_as_pg[@]}" "$pg_bin/initdb" -D "$_pg_work/pg" -U lesionmap -A trust -E UTF8 --no-sync >"$_pg_work/initdb.log" 2>&1 \
    || { cat "$_pg_work/initdb.log" >&2; return 1; }
  "${_as_pg[@]}" "$pg_bin/pg_ctl" -D "$_pg_work/pg" -l "$_pg_work/pg.log" -w -t 60 start -o \
    "-c listen_addresses=127.0.0.1 -p $pg_port -k $_pg_work -c fsync=off -c synchronous_commit=off -c full_page_writes=off" \
    >/dev/null || { cat "$_pg_work/pg.log" >&2; return 1; }
  _pg_started=1
  redis-server --bind 127.0.0.1 --port "$redis_port" --save "" --appendonly no --daemonize no >"$_pg_work/redis.log" &
  _redis_pid=$!

  export LESIONMAP_TEST_DATABASE_URL="postgresql+psycopg://lesionmap@127.0.0.1:$pg_port/postgres"
  export LESIONMAP_TEST_REDIS_URL="redis://127.0.0.1:$redis_port/0"
  echo "pg-redis: PostgreSQL $("$pg_bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$pg_port, Redis on 127.0.0.1:$redis_port"
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  set -euo pipefail
  if [ $# -eq 0 ]; then echo "usage: bash scripts/pg-redis.sh COMMAND [ARG ...]" >&2; exit 64; fi
  if reason=$(pg_redis_missing); then echo "pg-redis: $reason" >&2; exit 2; fi
  pg_redis_start
  "$@"
fi
