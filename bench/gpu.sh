#!/usr/bin/env bash
# The simulator and GA benchmarks on an accelerator, in one prepared run of under 8 minutes.
#
#   bash bench/gpu.sh            # on a GPU machine: pool sized for the device
#   bash bench/gpu.sh --cpu      # the CPU path (a small dry run of the same steps)
#
# Prints the JSON of bench/sim.py (10R x 15B, the full table) and of bench/ga.py
# (whole paper-preset generations on a sample of cells), then one summary line
# with agent-steps/s and the extrapolated paper Stage 1 hours. Results are also
# written under $OUT (default /tmp/hdsl-gpu). Python: $PYTHON, else .venv/bin/python,
# else python3; it needs jax with the accelerator's plugin installed (nothing is
# downloaded here). Each step has its own time limit, so the whole stays under 8 min.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-}
if [ -z "$PY" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
OUT=${OUT:-/tmp/hdsl-gpu}
mkdir -p "$OUT"
start=$(date +%s)

platform=$("$PY" -c 'import jax; print(jax.devices()[0].platform)')
if [ "${1:-}" = "--cpu" ]; then platform=cpu; fi
echo "gpu.sh: python $PY, platform $platform, $("$PY" -c 'import jax; print(jax.devices())')" >&2
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null >&2 || true

if [ "$platform" = "gpu" ] || [ "$platform" = "cuda" ] || [ "$platform" = "rocm" ]; then
  # Pool: as many slots as fit in a quarter of the device's memory at ~64 KiB a slot (10x15,
  # full table, with the grouped dispatch's temporaries), a power of two in [16384, 262144].
  chunk=$("$PY" - <<'EOF'
import jax
limit = (jax.devices()[0].memory_stats() or {}).get("bytes_limit", 16 << 30)
slots = max(16384, min(262144, limit // 4 // (64 << 10)))
print(1 << (slots.bit_length() - 1))
EOF
)
  episodes=$chunk
  sim_args=(--scenario 10x15 --episodes "$episodes" --chunk "$chunk" --oo-seconds 2 --numpy-seconds 20
            --hdsl-seconds 60)
  ga_args=(--cells 1x1,5x8 --shapes padded,auto --slots 65536)  # two compilations (5x8, 1x1)
  sim_limit=300; ga_limit=150
else
  # CPU: a dry run of the same steps, small (the full CPU figures come from bench/sim.py and bench/ga.py)
  chunk=512
  sim_args=(--scenario 2x3 --episodes 256 --chunk "$chunk" --oo-seconds 1 --numpy-seconds 5 --hdsl-seconds 10)
  ga_args=(--cells 1x1,5x8 --fraction 0.02)
  sim_limit=300; ga_limit=150
fi
echo "gpu.sh: pool $chunk slots; bench/sim.py ${sim_args[*]}" >&2

timeout "$sim_limit" "$PY" bench/sim.py "${sim_args[@]}" --json > "$OUT/sim.json"
cat "$OUT/sim.json"
echo "gpu.sh: bench/ga.py ${ga_args[*]} ($(( $(date +%s) - start )) s so far)" >&2
timeout "$ga_limit" "$PY" bench/ga.py "${ga_args[@]}" --json > "$OUT/ga.json"
cat "$OUT/ga.json"

"$PY" - "$OUT/sim.json" "$OUT/ga.json" "$platform" "$(( $(date +%s) - start ))" <<'EOF'
import json, sys
sim = json.load(open(sys.argv[1]))[0]
ga = json.load(open(sys.argv[2]))
a = sim["agent_steps_per_s"]
print(json.dumps({"summary": {"platform": sys.argv[3], "scenario": sim["scenario"], "episodes": sim["episodes"],
                              "hdsl_agent_steps_per_s": a["hdsl"], "oo": a["oo"], "numpy_all_cores": a["numpy_all_cores"],
                              "ratio_vs_oo": sim["ratio_vs_oo"], "ratio_vs_numpy": sim["ratio_vs_numpy"],
                              "paper_stage1_hours": ga["paper_stage1_hours"], "ga_compile_s": ga["compile_s"],
                              "total_s": int(sys.argv[4])}}))
EOF
