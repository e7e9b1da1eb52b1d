#!/usr/bin/env bash
# Installs the system EGL/GL libraries the headless renderer needs, only when they are missing.
set -euo pipefail
have() { ldconfig -p | grep -q "$1"; }
if have libEGL.so.1 && have libEGL_mesa.so.0 && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
    exit 0
fi
echo "svkit: installing EGL/GL libraries (libegl1 libegl-mesa0 libgl1-mesa-dri)" >&2
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
