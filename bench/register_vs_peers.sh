#!/usr/bin/env bash
# storey-register against its peers on the real scan pair, in the same run:
#   small_gicp (PyPI): GICP and VGICP, end to end and align-only, 1 and 2 threads (our align
#     also without its fit-measure pass, the work small_gicp's align does);
#   PCL 1.13 (Debian): NDT (its tight-epsilon run: 0.5 m leaf, 1 m cells, eps 1e-4), 1 thread
#   (PCL's NDT does not thread; ours is shown on 1 and 2).
# Prints ours / theirs per stage (below 1.0: storey is faster) and each side's error against
# small_gicp_T_target_source.txt.
#
#   bash bench/register_vs_peers.sh          # RUNS=15 by default
#
# small_gicp goes into a venv under ${TMPDIR:-/tmp}; the PCL peer is built by
# ../shared/bench/pcl_peer/build.sh (apt-installs PCL's runtime libraries on first use).
set -euo pipefail
source "$(dirname "$0")/common.sh"
bench_venv "import small_gicp, numpy" small_gicp numpy
pcl="${TMPDIR:-/tmp}/pcl_peer/pcl_peer"
[ -x "$pcl" ] || bash "$shared/bench/pcl_peer/build.sh" >&2
cd "$root"
cargo build --release -q -p storey-register --example register_stages
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
./target/release/examples/register_stages --runs "$runs" --threads 1,2 --data "$data/lidar" > "$tmp/ours.json"
OMP_WAIT_POLICY=PASSIVE "$venv/bin/python" "$shared/bench/small_gicp_peer.py" \
  --data "$data/lidar" --runs "$runs" --threads 1,2 > "$tmp/small_gicp.json"
OMP_NUM_THREADS=1 "$pcl" --json --only ndt --runs "$runs" \
  --target "$data/lidar/fast_gicp_251370668.pcd" --source "$data/lidar/fast_gicp_251371071.pcd" \
  --gt "$data/lidar/small_gicp_T_target_source.txt" > "$tmp/pcl.json"
python3 - "$tmp" <<'PY'
import json, sys, os
d = sys.argv[1]
ours = json.load(open(os.path.join(d, "ours.json")))["by_threads"]
sg = json.load(open(os.path.join(d, "small_gicp.json")))["by_threads"]
pcl = json.load(open(os.path.join(d, "pcl.json")))
print(f"{'method/stage':<24} {'thr':>3} {'storey ms':>10} {'peer ms':>9} {'ratio':>6}  storey err      peer err")
for t in sorted(ours):
    for m in ("gicp", "vgicp"):
        o, s = ours[t][m], sg[t]
        res = s[f"{m}_end_to_end_result"]["vs_small_gicp_gt"]
        # "align, no fit": ours without the fit-measure pass (fitness, overlap, RMSE), which
        # small_gicp's align does not have: the same work on both sides.
        for stage, ok, sk in (("end to end", "end_to_end_ms", f"{m}_end_to_end_ms"), ("align only", "align_only_ms", f"{m}_align_only_ms"),
                              ("align, no fit", "align_no_fit_ms", f"{m}_align_only_ms")):
            a, b = o[ok]["median"], s[sk]["median"]
            print(f"{m + ' ' + stage:<24} {t:>3} {a:>10.2f} {b:>9.2f} {a / b:>6.2f}  "
                  f"{o['err_m']:.4f} m {o['err_deg']:.3f}°  {res['trans_m']:.4f} m {res['rot_deg']:.3f}°")
def find(j, key):
    if isinstance(j, dict):
        if key in j: return j[key]
        for v in j.values():
            r = find(v, key)
            if r is not None: return r
    if isinstance(j, list):
        for v in j:
            r = find(v, key)
            if r is not None: return r
    return None
tight = find(pcl, "ndt_tight") or find(pcl, "ndt")
e2e = tight["end_to_end_ms"]["median"]; al = tight["align_ms"]["median"]
# PCL's NDT is single-threaded: ours on 1 and on 2 threads against the same PCL run.
for t in sorted(ours):
    o = ours[t]["ndt"]
    print(f"{'ndt end to end (PCL)':<24} {t:>3} {o['end_to_end_ms']['median']:>10.2f} {e2e:>9.2f} {o['end_to_end_ms']['median'] / e2e:>6.2f}  "
          f"{o['err_m']:.4f} m {o['err_deg']:.3f}°  {tight['err_m']:.4f} m {tight['err_deg']:.3f}°")
    print(f"{'ndt align only (PCL)':<24} {t:>3} {o['align_only_ms']['median']:>10.2f} {al:>9.2f} {o['align_only_ms']['median'] / al:>6.2f}")
PY
