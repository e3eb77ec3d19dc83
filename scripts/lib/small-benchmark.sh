# Sourced by the scripts that reproduce results on the small benchmark, after they set `out`:
# builds openvln (scripts/setup), makes the dataset (small, seed 0) with its 25% partition and
# MiniLM embeddings if missing, and sets `bin`, `data`, `cfg` and `timed NAME CMD...` (runs CMD
# and appends its seconds to $out/timings.txt).
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/openvln/target}"
scripts/setup
export OPENVLN_MINILM_DIR="${OPENVLN_MINILM_DIR:-$(scripts/install-minilm)}"
# One rayon thread per core is the default; candle's matmuls share it.
bin="$CARGO_TARGET_DIR/release/openvln"
data=data/small
cfg=configs/small.toml
mkdir -p "$out"

# A dataset is complete when its summary lists its files (older summaries do not: regenerate).
if ! grep -q '"train_25pct.jsonl"' "$data/summary.json" 2>/dev/null; then
  "$bin" dataset generate --scale small --seed 0 --fraction 0.25 --out "$data"
fi
"$bin" dataset embed --data "$data"

timed() { local name=$1; shift; local t0=$SECONDS; "$@"; echo "$name: $((SECONDS - t0)) s" | tee -a "$out/timings.txt"; }
