#!/usr/bin/env bash
# The scale-out check: a throw-away PostgreSQL and Redis on loopback, the API-level suite (and the
# migrations and database tests, and the schemathesis contract run) on PostgreSQL, then two `lesionmap worker` processes on Redis sharing
# two procedures, checked against one SQLite process. Both servers are stopped on exit.
#
# scripts/pg-redis.sh starts the servers; without Debian's `postgresql`, `redis-server` or psycopg this
# says so and exits 0, or fails under CI=true (CI must not pass a check it never ran). Extra arguments
# go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate

skip() {
  if [ "${CI:-}" = true ]; then echo "test-scaleout: FAILED under CI: $1" >&2; exit 1; fi
  echo "test-scaleout: skipped ($1)"; exit 0
}
. scripts/pg-redis.sh
if reason=$(pg_redis_missing); then skip "$reason"; fi
pg_redis_start

python -m pytest -q -p no:cacheprovider -m "not slow and not browser" tests/api tests/core/test_migrations.py tests/core/test_db.py \
  tests/workers "$@"
# The API's contract (schemathesis) on PostgreSQL, as `pytest -m slow` checks it on SQLite.
python -m pytest -q -p no:cacheprovider -m slow tests/api/test_fuzz.py "$@"
python -m pytest -q -p no:cacheprovider -m slow -s tests/commands/test_serve_worker.py \
  -k "two_workers_on_postgresql" "$@"
