#!/usr/bin/env bash
# storey's pure-Rust ONNX runtime (storey_perceive::onnx) against ONNX Runtime (PyPI
# onnxruntime, one intra-op thread) on storey's segmentation network
# (crates/perceive/models/elevator-seg.onnx), on the same held-out simulator views, in the
# same run. Prints the median milliseconds a view of each and ours / theirs (below 1.0:
# storey is faster), and the largest difference between the two runtimes' logits.
#
#   bash bench/segment_vs_onnxruntime.sh        # RUNS=15 by default; VIEWS=8
#
# onnxruntime and numpy go into a virtual environment under ${TMPDIR:-/tmp} on first use
# (never a dependency of storey).
set -euo pipefail
source "$(dirname "$0")/common.sh"
bench_venv "import onnxruntime, numpy" onnxruntime numpy
cd "$root"
views=${VIEWS:-8}
cargo build --release -q -p storey-perceive --example segment_timing
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
./target/release/examples/segment_timing --out "$tmp" --views "$views" --runs "$runs" > "$tmp/ours.json"
"$venv/bin/python" - "$tmp" "$views" "$runs" crates/perceive/models/elevator-seg.onnx <<'PY'
import json, sys, time
import numpy as np
import onnxruntime as ort
d, n, runs, model = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
o = ort.SessionOptions()
o.intra_op_num_threads = 1
o.inter_op_num_threads = 1
s = ort.InferenceSession(model, o, providers=["CPUExecutionProvider"])
x = np.fromfile(f"{d}/inputs.f32", "<f4").reshape(n, 1, 1, 120, 160)
ours = np.fromfile(f"{d}/logits.f32", "<f4").reshape(n, 1, 3, 480, 640)
diff = max(float(np.abs(s.run(None, {"image": x[i]})[0] - ours[i]).max()) for i in range(n))
times = []
for _ in range(runs):
    for i in range(n):
        t = time.perf_counter()
        s.run(None, {"image": x[i]})
        times.append((time.perf_counter() - t) * 1e3)
times.sort()
theirs = times[len(times) // 2]
mine = json.load(open(f"{d}/ours.json"))["median_ms"]
print(f"{'runtime':<28} {'median ms':>10}")
print(f"{'storey_perceive::onnx':<28} {mine:>10.2f}")
print(f"{'onnxruntime ' + ort.__version__:<28} {theirs:>10.2f}")
print(f"ratio (ours / theirs): {mine / theirs:.2f}; largest logit difference {diff:.2e} over {n} views")
PY
