#!/usr/bin/env bash
# storey-cloud against small_gicp (PyPI) on the same real scan, in the same run, at 1 and 2
# threads: voxel downsampling (0.25 m), KD-tree build, covariances (k = 20). Prints each
# stage's median time as ours / theirs (below 1.0: storey is faster).
#
#   bash bench/cloud_vs_small_gicp.sh            # RUNS=15 by default
#
# small_gicp is installed into a virtual environment under ${TMPDIR:-/tmp} on first use
# (never a dependency of storey). OMP_WAIT_POLICY=PASSIVE: with OpenMP's spinning default,
# small_gicp at 2 threads is 3-8x slower and noisy on a 2-core machine (its peer script says).
set -euo pipefail
source "$(dirname "$0")/common.sh"
bench_venv "import small_gicp, numpy" small_gicp numpy
cd "$root"
cargo build --release -q -p storey-cloud --example cloud_stages
ours=$(mktemp) theirs=$(mktemp)
trap 'rm -f "$ours" "$theirs"' EXIT
./target/release/examples/cloud_stages --runs "$runs" --threads 1,2 --data "$data/lidar" > "$ours"
OMP_WAIT_POLICY=PASSIVE "$venv/bin/python" "$shared/bench/small_gicp_peer.py" \
  --data "$data/lidar" --runs "$runs" --threads 1,2 > "$theirs"
python3 - "$ours" "$theirs" <<'PY'
import json, sys
ours = json.load(open(sys.argv[1]))["by_threads"]
theirs = json.load(open(sys.argv[2]))["by_threads"]
stages = [("downsample 0.25 m", "downsample_ms", "downsample_target_ms"),
          ("kd-tree build", "kdtree_ms", "kdtree_target_ms"),
          ("covariances k=20", "covariances_ms", "covariances_target_ms")]
print(f"{'stage':<20} {'threads':>7} {'storey ms':>10} {'small_gicp ms':>14} {'ratio':>6}")
for t in sorted(ours):
    o, s = ours[t], theirs[t]
    # small_gicp's parallel voxel grid may keep a few duplicate voxels at chunk borders.
    print(f"# {t} thread(s): downsampled points storey {o['downsampled_points']}, small_gicp {s['downsampled_points']['target']}")
    for name, ok, sk in stages:
        a, b = o[ok]["median"], s[sk]
        print(f"{name:<20} {t:>7} {a:>10.3f} {b:>14.3f} {a / b:>6.2f}")
PY
