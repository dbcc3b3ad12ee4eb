# Shared set-up of the bench/ scripts: paths, RUNS, and the small_gicp venv (never a
# dependency of storey). Sourced, not run.
root=$(cd "$(dirname "${BASH_SOURCE[1]}")/.." && pwd)
shared=${STOREY_SHARED:-$root/../shared}
data=${STOREY_DATA:-$shared/data}
venv=${STOREY_BENCH_VENV:-${TMPDIR:-/tmp}/storey-bench-venv}
runs=${RUNS:-15}
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import small_gicp, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q small_gicp numpy
fi
