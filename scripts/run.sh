#!/usr/bin/env bash
# The main job on a fresh machine: set up, then `lesionmap demo` (a synthetic procedure with every
# layer computed, a printed demo login, the review tool on http://127.0.0.1:8000/).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
exec lesionmap demo "$@"
