#!/usr/bin/env bash
# storey-perceive's tag36h11 detector against the reference AprilTag C library (through
# pyapriltags, driven by ../shared/bench/apriltag_peer.py) on the three real photos of
# ../shared/data/apriltag/apriltag_test, in the same run, one thread, at the settings of
# the upstream test (quad_decimate 1, refine_edges off) and at the libraries' default edge
# refinement. Prints each photo's median time as ours / theirs (below 1.0: storey is faster)
# and the tags each side found.
#
#   bash bench/apriltag_vs_c.sh            # RUNS=15 by default
#
# pyapriltags, numpy and Pillow go into a virtual environment under ${TMPDIR:-/tmp} on first
# use (never a dependency of storey).
set -euo pipefail
source "$(dirname "$0")/common.sh"
bench_venv "import pyapriltags, numpy, PIL" pyapriltags numpy Pillow
cd "$root"
cargo build --release -q -p storey-perceive --example tag_photos
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for refine in 0 1; do
  flag=--no-refine-edges
  [ "$refine" = 1 ] && flag=--refine-edges
  ./target/release/examples/tag_photos --runs "$runs" --refine-edges "$refine" \
    --data "$data/apriltag/apriltag_test" > "$tmp/ours$refine.json"
  "$venv/bin/python" "$shared/bench/apriltag_peer.py" --data "$data/apriltag" --runs "$runs" \
    --threads 1 --quad-decimate 1 "$flag" --no-synthetic --json "$tmp/theirs$refine.json" > /dev/null
done
python3 - "$tmp" <<'PY'
import json, sys
d = sys.argv[1]
print(f"{'photo':<28} {'refine':>6} {'storey ms':>10} {'C ms':>8} {'ratio':>6} {'tags storey/C/truth':>20}")
for refine in (0, 1):
    ours = {r["image"]: r for r in json.load(open(f"{d}/ours{refine}.json"))["images"]}
    theirs = json.load(open(f"{d}/theirs{refine}.json"))
    total_o = total_t = 0.0
    for img in theirs["images"]:
        o = ours[img["image"]]
        a, b = o["median"], img["time_ms"]["median"]
        total_o += a
        total_t += b
        print(f"{img['image']:<28} {refine:>6} {a:>10.3f} {b:>8.3f} {a / b:>6.2f} "
              f"{o['detected']:>8}/{img['detected']}/{img['gt']}")
    print(f"{'all three':<28} {refine:>6} {total_o:>10.3f} {total_t:>8.3f} {total_o / total_t:>6.2f}")
PY
