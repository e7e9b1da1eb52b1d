#!/usr/bin/env bash
# A newcomer's install, as CI checks it, three ways, each into a fresh venv (no checkout on the path): a
# wheel built by `python -m build`, with which the README's commands run (the demo from an empty directory,
# its scene and meshes coming from the installed package, then the bunny example from the checkout);
# `pip install .`; and `pip install git+file://...` of the committed tree — each of those runs `svkit demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
quiet() {  # run a noisy installer, showing its output only if it fails
    "$@" > "$work/install.log" 2>&1 || { cat "$work/install.log"; return 1; }
}
quiet .venv/bin/python -m build --wheel --outdir "$work/dist" .
python3 -m venv "$work/venv"
quiet "$work/venv/bin/python" -m pip install "$work"/dist/svkit-*.whl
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
for how in source git; do
    python3 -m venv "$work/venv-$how"
    target=$([ "$how" = source ] && echo "$root" || echo "git+file://$root")
    quiet "$work/venv-$how/bin/python" -m pip install "$target"
    (cd "$work" && "$work/venv-$how/bin/svkit" demo --out "$work/demo-$how" > /dev/null && test -s "$work/demo-$how/demo.png")
done
echo "wheel smoke test: svkit $("$svkit" --version | awk '{print $NF}') from a built wheel ran the README's" \
     "commands; pip install . and pip install git+file:// each ran svkit demo"
