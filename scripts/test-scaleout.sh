#!/usr/bin/env bash
# The scale-out check: a throw-away PostgreSQL and Redis on loopback, the API-level suite (and the
# migrations and database tests) on PostgreSQL, then two `lesionmap worker` processes on Redis sharing
# two procedures, checked against one SQLite process. Both servers are stopped on exit.
#
# Needs Debian's `postgresql` and `redis-server` (scripts/setup.sh installs them when run as root) and
# psycopg (the `postgres` extra); without them it says so and exits 0, or fails under CI=true (CI must
# not pass a check it never ran). PostgreSQL refuses to run as
# root, so as root the cluster runs as the `postgres` user. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate

pg_bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
skip() {
  if [ "${CI:-}" = true ]; then echo "test-scaleout: FAILED under CI: $1" >&2; exit 1; fi
  echo "test-scaleout: skipped ($1)"; exit 0
}
if [ -z "$pg_bin" ] || [ ! -x "$pg_bin/initdb" ] || ! command -v redis-server >/dev/null; then
  skip "needs Debian's postgresql and redis-server: apt-get install postgresql redis-server"
fi
python -c "import psycopg" 2>/dev/null || skip "psycopg is not installed: pip install -e '.[postgres]'"

free_port() { python -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
as_pg=()
if [ "$(id -u)" = 0 ]; then
  id postgres >/dev/null 2>&1 || { echo "test-scaleout: running as root needs the 'postgres' user" >&2; exit 1; }
  as_pg=(runuser -u postgres --)
fi

work=$(mktemp -d /tmp/lesionmap-scaleout.XXXXXX)
chmod 755 "$work"
[ ${#as_pg[@]} -gt 0 ] && chown postgres "$work"
pg_port=$(free_port)
redis_port=$(free_port)
redis_pid=""
pg_started=""
cleanup() {
  [ -n "$pg_started" ] && "${as_pg[@]}" "$pg_bin/pg_ctl" -D "$work/pg" -m fast -w stop >/dev/null 2>&1 || true
  [ -n "$redis_pid" ] && kill "$redis_pid" 2>/dev/null && wait "$redis_pid" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

# A test cluster: trust on loopback only, its socket in the work dir, and no fsync (nothing here
# needs to survive a crash).
"${as_pg[@]}" "$pg_bin/initdb" -D "$work/pg" -U lesionmap -A trust -E UTF8 --no-sync >"$work/initdb.log" 2>&1 \
  || { cat "$work/initdb.log" >&2; exit 1; }
"${as_pg[@]}" "$pg_bin/pg_ctl" -D "$work/pg" -l "$work/pg.log" -w -t 60 start -o \
  "-c listen_addresses=127.0.0.1 -p $pg_port -k $work -c fsync=off -c synchronous_commit=off -c full_page_writes=off" \
  >/dev/null || { cat "$work/pg.log" >&2; exit 1; }
pg_started=1
redis-server --bind 127.0.0.1 --port "$redis_port" --save "" --appendonly no --daemonize no >"$work/redis.log" &
redis_pid=$!

export LESIONMAP_TEST_DATABASE_URL="postgresql+psycopg://lesionmap@127.0.0.1:$pg_port/postgres"
export LESIONMAP_TEST_REDIS_URL="redis://127.0.0.1:$redis_port/0"
echo "test-scaleout: PostgreSQL $("$pg_bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$pg_port, Redis on 127.0.0.1:$redis_port"

python -m pytest -q -p no:cacheprovider -m "not slow and not browser" tests/api tests/core/test_migrations.py tests/core/test_db.py \
  tests/workers "$@"
python -m pytest -q -p no:cacheprovider -m slow -s tests/commands/test_serve_worker.py \
  -k "two_workers_on_postgresql" "$@"
