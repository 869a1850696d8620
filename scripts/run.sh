#!/usr/bin/env bash
# The main job on a fresh machine: set up, make sure a login exists, and serve the review tool.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
if lesionmap demo --help >/dev/null 2>&1 && ! lesionmap demo --help 2>&1 | grep -q "not available"; then
  exec lesionmap demo "$@"
fi
email=${LESIONMAP_DEMO_EMAIL:-demo@lesionmap.local}
password=$(python -c 'import secrets; print(secrets.token_urlsafe(12))')
if echo "$password" | lesionmap createuser "$email" --password-stdin --name "Demo physician" >/dev/null 2>&1; then
  echo "log in as $email with password $password"
else
  echo "$password" | lesionmap createuser "$email" --password-stdin --name "Demo physician" --update >/dev/null
  echo "log in as $email with password $password (reset)"
fi
exec lesionmap serve "$@"
