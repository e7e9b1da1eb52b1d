#!/usr/bin/env bash
# A newcomer's install, as CI checks it: build svkit's wheel, install it into a fresh venv (no checkout on
# the path), and run the README's commands with that venv's svkit: the demo from an empty directory (its
# scene and meshes come from the installed package), then the bunny example from the checkout.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
.venv/bin/python -m pip wheel -q --no-deps -w "$work/dist" . 2>&1 | grep -v "^WARNING: Location" || true
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q "$work"/dist/svkit-*.whl 2>&1 | grep -v "^WARNING: Location" || true
svkit="$work/venv/bin/svkit"
(cd "$work" && "$svkit" demo --out "$work/demo" > /dev/null && test -s "$work/demo/demo.png")
mkdir -p "$work/out"
"$svkit" bake data/meshes/bunny.ply --light 0.3,0.5,0.4,1 --light 0.2,1,0.1,0 -o "$work/out/bunny.svb" > /dev/null
"$svkit" verify data/meshes/bunny.ply --bake "$work/out/bunny.svb" > /dev/null
"$svkit" render "$work/out/bunny.svb" --size 320x240 -o "$work/out/bunny.png" --stats "$work/out/bunny-stats.json" > /dev/null
"$svkit" verify-render "$work/out/bunny.svb" --size 160x120 --method zfail > /dev/null
"$svkit" export "$work/out/bunny.svb" -o "$work/out/vol.glb" > /dev/null
"$svkit" web "$work/out/bunny.svb" -o "$work/out/site" > /dev/null
test -s "$work/out/site/vendor/three/build/three.module.js"
echo "wheel smoke test: svkit $("$svkit" --version | awk '{print $NF}') from a built wheel ran the README's commands"
