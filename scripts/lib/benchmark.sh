# Sourced by the scripts that reproduce results, after they set `out` (and `scale`: small, the
# default, or full): builds openvln (scripts/setup), makes the dataset (seed 0) with its 25%
# partition and MiniLM embeddings if missing, and sets `bin`, `data` (data/<scale>), `cfg`
# (configs/small.toml, or configs/medium.toml at full scale) and `timed NAME CMD...` (runs CMD
# and appends its seconds to $timings, default $out/timings.txt).
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/openvln/target}"
scripts/setup
export OPENVLN_MINILM_DIR="${OPENVLN_MINILM_DIR:-$(scripts/install-minilm)}"
# One rayon thread per core is the default; candle's matmuls share it.
bin="$CARGO_TARGET_DIR/release/openvln"
scale="${scale:-small}"
data="data/$scale"
case "$scale" in
  small) cfg=configs/small.toml ;;
  full) cfg=configs/medium.toml ;;
  *) echo "scale must be small or full, not $scale" >&2; exit 2 ;;
esac
mkdir -p "$out"

# A dataset is complete when its summary lists its files (older summaries do not: regenerate).
if ! grep -q '"train_25pct.jsonl"' "$data/summary.json" 2>/dev/null; then
  "$bin" dataset generate --scale "$scale" --seed 0 --fraction 0.25 --out "$data"
fi
"$bin" dataset embed --data "$data"

timed() { local name=$1; shift; local t0=$SECONDS; "$@"; echo "$name: $((SECONDS - t0)) s" | tee -a "${timings:-$out/timings.txt}"; }
