# Shared set-up of the bench/ scripts: paths, RUNS, and the peers' Python venv (never a
# dependency of storey). Sourced, not run.
root=$(cd "$(dirname "${BASH_SOURCE[1]}")/.." && pwd)
shared=${STOREY_SHARED:-$root/../shared}
data=${STOREY_DATA:-$shared/data}
venv=${STOREY_BENCH_VENV:-${TMPDIR:-/tmp}/storey-bench-venv}
runs=${RUNS:-15}
# bench_venv IMPORTS PACKAGE...: the venv, with PACKAGE... installed unless IMPORTS runs.
bench_venv() {
  local imports=$1
  shift
  if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "$imports" 2>/dev/null; then
    [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
    "$venv/bin/pip" install -q "$@"
  fi
}
