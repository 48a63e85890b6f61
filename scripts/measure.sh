#!/usr/bin/env bash
# The project's own measurements, experiment by experiment, into the kept run folder
# measured/<preset> (DEVELOPERS.md, "The measured run folders"). Resumable: run it again after an
# interruption and it reuses every finished model and resumes the one in training.
#
#   scripts/measure.sh quick|paper [JOBS] [THREADS]      (defaults: 2 jobs of 1 thread)
#
# It runs a copy of the release binary, so rebuilding while it runs changes nothing under it.
# Commit measured/<preset> (and the documents `make tables` regenerates) when an experiment ends.
set -euo pipefail
cd "$(dirname "$0")/.."
preset=${1:?usage: scripts/measure.sh quick|paper [JOBS] [THREADS]}
jobs=${2:-2}
threads=${3:-1}
case "$preset" in
  # Issue order: what the documents need first, then the studies that rest on them, then the page.
  quick) queue=(exp1 exp2 exp3 exp4 penalty_resnet controls e0 exp5 exp5_attempts init_tch penalty schedule v2 theory exp6 all) ;;
  # The paper's own protocol where this machine reaches it: Exp 1–3, then the controls at seed 42.
  paper) queue=(exp1,exp2,exp3 "controls --seeds 42") ;;
  *) echo "measure.sh: preset '$preset' is not quick or paper" >&2; exit 2 ;;
esac
make build >/dev/null
bin=$(mktemp -d)/ecnp
cp target/release/ecnp target/release/ecnp-robot "$(dirname "$bin")/"
echo "measure: $preset into measured/$preset with $jobs jobs of $threads threads, binary of $(git rev-parse --short HEAD)"
for item in "${queue[@]}"; do
  read -r -a args <<<"$item"
  echo "=== ${args[*]} $(date -Is)"
  "$bin" reproduce "${args[@]}" --preset "$preset" --out "measured/$preset" --jobs "$jobs" --threads "$threads" \
    || echo "=== ${args[*]} FAILED (exit $?)"
done
echo "=== done $(date -Is)"
