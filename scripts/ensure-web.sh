#!/usr/bin/env bash
# Installs what the browser and glTF-validator tests need, only when it is missing: Node.js and npm (Debian),
# the pinned npm packages of web/package-lock.json (three, gltf-validator) and Chromium (Debian's package).
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
missing=()
command -v node >/dev/null && command -v npm >/dev/null || missing+=(nodejs npm)
command -v chromium >/dev/null || command -v chromium-browser >/dev/null || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
    echo "svkit: installing ${missing[*]}" >&2
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi
if [ ! -f web/node_modules/.svkit-installed ] || [ web/package-lock.json -nt web/node_modules/.svkit-installed ]; then
    echo "svkit: installing the pinned npm packages of web/package-lock.json" >&2
    npm ci --prefix web --no-audit --no-fund --loglevel=error >/dev/null
    touch web/node_modules/.svkit-installed
fi
