#!/usr/bin/env bash
# Fresh-machine set-up: a virtual environment at .venv with ipd-zoo installed.
# The CPU build of torch goes in first: a bare "torch" requirement would pull a multi-GB CUDA build.
# Every package is installed at the version requirements/lock.txt names (regenerate it with
# scripts/lock.sh), so that a fresh clone computes what the committed figures say.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/extras.sh
lock=requirements/lock.txt

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "[setup] creating .venv"
    "$PYTHON" -m venv .venv
fi
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
    echo "[setup] installing the CPU build of torch"
    .venv/bin/python -m pip install --quiet --upgrade pip
    # TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu picks the index; unset, pip's own.
    torch_index=()
    if [ -n "${TORCH_INDEX_URL:-}" ]; then torch_index=(--index-url "$TORCH_INDEX_URL"); fi
    .venv/bin/python -m pip install --quiet "${torch_index[@]}" -c "$lock" torch
fi
# IPD_ZOO_EXTRAS picks the extras (comma-separated, e.g. "train,report,render,test"; "none" for the
# environment side alone); unset, every extra, as the test suite needs (about 2.4 GB).
all_extras=$IPD_ZOO_ALL_EXTRAS
extras=${IPD_ZOO_EXTRAS:-$all_extras}
case "$extras" in
    all) extras=$all_extras ;;
    none) extras="" ;;
esac
target="."
if [ -n "$extras" ]; then target=".[$extras]"; fi
# Reinstall the project only when its requirements or the lock changed, or an extra asked for is
# not installed yet (the stamp holds the requirements' hash, then the extras installed; a choice
# of fewer extras than are installed, e.g. the main job's after the tests', installs nothing).
stamp=.venv/.ipd-zoo-installed
requirements_hash=$(cat pyproject.toml "$lock" | sha256sum | cut -d' ' -f1)
installed=""
if [ -f "$stamp" ] && [ "$(sed -n 1p "$stamp")" = "$requirements_hash" ]; then
    installed=$(sed -n 2p "$stamp")
fi
missing=""
for extra in ${extras//,/ }; do
    case ",$installed," in *",$extra,"*) ;; *) missing="$missing,$extra" ;; esac
done
if [ ! -f "$stamp" ] || [ "$(sed -n 1p "$stamp")" != "$requirements_hash" ] || [ -n "$missing" ]; then
    echo "[setup] installing ipd-zoo with extras: ${extras:-none} (set IPD_ZOO_EXTRAS to choose), versions from $lock"
    if [ "$extras" = "$all_extras" ]; then
        echo "[setup] every extra is about 2.4 GB: this may take a few minutes, and pip is quiet meanwhile"
    else
        echo "[setup] this may take a minute or more, and pip is quiet meanwhile"
    fi
    .venv/bin/python -m pip install --quiet -c "$lock" -e "$target"
    # An older set-up may have left packages the lock no longer names (e.g. a newer mujoco's
    # extra parts): remove them, so the environment holds locked versions only.
    stale=$(.venv/bin/python scripts/unlocked_packages.py "$lock")
    if [ -n "$stale" ]; then
        echo "[setup] removing packages the lock does not name: $stale"
        .venv/bin/python -m pip uninstall --quiet -y $stale
    fi
    union=$(echo "$installed,$extras" | tr ',' '\n' | sed '/^$/d' | sort -u | paste -sd, -)
    printf '%s\n%s\n' "$requirements_hash" "$union" > "$stamp"
    echo "[setup] ipd-zoo installed"
fi
# Off-screen rendering (scripts/watch.py) needs EGL (or OSMesa): MuJoCo cannot draw without one.
gl_libs=$(ldconfig -p 2>/dev/null || true)
if ! { grep -q libEGL.so.1 <<<"$gl_libs" && grep -q libEGL_mesa.so <<<"$gl_libs"; } \
        && ! grep -q libOSMesa.so <<<"$gl_libs"; then
    gl_packages="libegl1 libegl-mesa0 libgl1-mesa-dri"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "[setup] installing EGL for off-screen rendering ($gl_packages)"
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $gl_packages >/dev/null; } \
            || echo "[setup] could not install $gl_packages: videos (scripts/watch.py) will not work"
    else
        echo "[setup] hint: videos (scripts/watch.py) need EGL: sudo apt-get install -y $gl_packages"
    fi
fi
