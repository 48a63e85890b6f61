#!/usr/bin/env bash
# One-time set-up of what the Rust build links against, idempotent and quick when already done:
#   1. a Python venv with torch==$TORCH_VERSION (libtorch for tch), stored once per user in
#      $ECNP_CACHE and linked from ./.venv so that every clone shares one 4.7 GB install;
#   2. libmujoco $MUJOCO_VERSION taken from the PyPI wheel `mujoco`, unpacked under ./.deps/.
# Each step builds in a temporary place and renames into place, so an interrupted run leaves nothing
# half-installed.
set -euo pipefail

TORCH_VERSION=${TORCH_VERSION:-2.13.0}
MUJOCO_VERSION=${MUJOCO_VERSION:-3.17.0}
PY=${PY:-python3}
ECNP_CACHE=${ECNP_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/ecnp}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

command -v "$PY" >/dev/null || { echo "setup: $PY not found; install CPython 3 with venv and pip" >&2; exit 1; }
pytag=$("$PY" -c 'import sys; print(f"py{sys.version_info[0]}.{sys.version_info[1]}")')
store="$ECNP_CACHE/venv-torch-$TORCH_VERSION-$pytag"
stamp=".ecnp-torch-$TORCH_VERSION"

# --- 1. torch venv ---------------------------------------------------------------------------
if [ ! -e "$store/$stamp" ]; then
  echo "setup: installing torch==$TORCH_VERSION into $store (about 4.7 GB, first time only)"
  mkdir -p "$ECNP_CACHE"
  tmp="$store.tmp.$$"
  rm -rf "$tmp"
  "$PY" -m venv "$tmp"
  "$tmp/bin/pip" install --quiet --no-input --disable-pip-version-check "torch==$TORCH_VERSION" safetensors numpy
  # A venv records its own path in scripts; it is used only through its python, which is relocatable
  # for our purpose (torch-sys runs `python -c`), so the rename is safe.
  rm -rf "$store"
  mv "$tmp" "$store"
  # Re-create the entry points at the final path so `pip` and `python` scripts point at it.
  "$PY" -m venv --upgrade "$store" >/dev/null
  "$store/bin/python" -c "import torch, sys; assert torch.__version__.split('+')[0] == '$TORCH_VERSION', torch.__version__"
  touch "$store/$stamp"
fi
if [ -L .venv ] || [ ! -e .venv ]; then
  ln -sfn "$store" .venv
elif [ ! -e ".venv/$stamp" ]; then
  echo "setup: ./.venv exists but is not a torch==$TORCH_VERSION venv made by this script; move it away" >&2
  exit 1
fi

# --- 2. libmujoco ----------------------------------------------------------------------------
mjdir=".deps/mujoco-$MUJOCO_VERSION/lib"
if [ ! -e "$mjdir/libmujoco.so" ]; then
  echo "setup: fetching libmujoco $MUJOCO_VERSION from the mujoco wheel"
  wheels="$ECNP_CACHE/wheels"
  mkdir -p "$wheels"
  ls "$wheels"/mujoco-"$MUJOCO_VERSION"-*.whl >/dev/null 2>&1 ||
    "$PY" -m pip download --quiet --no-deps --only-binary=:all: --disable-pip-version-check \
      "mujoco==$MUJOCO_VERSION" -d "$wheels"
  whl=$(ls "$wheels"/mujoco-"$MUJOCO_VERSION"-*.whl | head -n 1)
  tmp=".deps/mujoco-$MUJOCO_VERSION.tmp.$$"
  rm -rf "$tmp"
  mkdir -p "$tmp/lib"
  "$PY" - "$whl" "$tmp/lib" "$MUJOCO_VERSION" <<'PYEOF'
import sys, zipfile, shutil, os
whl, out, ver = sys.argv[1:]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(whl) as z, z.open(name) as src, open(os.path.join(out, f"libmujoco.so.{ver}"), "wb") as dst:
    shutil.copyfileobj(src, dst)
PYEOF
  ln -s "libmujoco.so.$MUJOCO_VERSION" "$tmp/lib/libmujoco.so"
  rm -rf ".deps/mujoco-$MUJOCO_VERSION"
  mv "$tmp" ".deps/mujoco-$MUJOCO_VERSION"
fi
echo "setup: ok (torch $TORCH_VERSION in .venv -> $store; libmujoco in $mjdir)"
