#!/usr/bin/env bash
# Installs hoigpt's Debian packages and fetches its npm assets into a cache folder outside git.
# Idempotent: packages already present and assets already verified are skipped.
#   scripts/setup.sh [--sanitize]    (--sanitize: also clang for make fuzz / make test-sanitize)
set -euo pipefail

ASSETS="${HOIGPT_ASSETS:-$HOME/.cache/hoigpt/assets}"
PACKAGES=(build-essential cmake ninja-build pkg-config
  libtorch-dev libopenblas0-pthread libgloo-dev libsentencepiece-dev sentencepiece
  nlohmann-json3-dev libtinygltf-dev libcli11-dev libgtest-dev libbenchmark-dev libpng-dev zlib1g-dev libassimp-dev libcpp-httplib-dev python3-numpy chromium)

# `make fuzz` and `make test-sanitize` (scripts/setup.sh --sanitize): clang with its sanitizer and libFuzzer runtimes.
if [ "${1:-}" = "--sanitize" ]; then
  PACKAGES+=(clang libclang-rt-dev llvm)
fi

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# node and npm may come from outside Debian (as on this project's machines): only ask apt when absent.
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)
# python3 prints the table of scripts/tokenizer_ablation.sh; Debian's python3-numpy (used through
# /usr/bin/python3) runs the LM's independent
# reference implementation in the tests (tests/reference/t5_numpy.py).
command -v python3 >/dev/null 2>&1 || missing+=(python3)
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: Debian packages present"
fi

# npm assets: name@version sha256
NPM_ASSETS=(
  "@webxr-input-profiles/assets@1.0.20 30df2a2268220fc0d0e034bed1550aabdd7a2500573c5216f64fc70d59c3d91e webxr-input-profiles-assets-1.0.20.tgz"
  "bunny@1.0.1 381e02c74b98cf18814d7bec794726ef70b9c67e037273e82054d0043f6ae303 bunny-1.0.1.tgz"
  "teapot@1.0.0 ebe7143533ff1a35ea25738b43112d36fd9ae072652bde9b2144057e7218890f teapot-1.0.0.tgz"
  "three@0.160.0 1ee2f935c4f555814b388e87b5ef78a44856bd2e9d0feb88643a6e193fb42856 three-0.160.0.tgz"
  "playwright-core@1.64.1 3af03703c967c95037454f2283f709d53ce804a4776d4219d319f5bbcc2a0185 playwright-core-1.64.1.tgz"
)
mkdir -p "$ASSETS/npm" "$ASSETS/hand" "$ASSETS/objects" "$ASSETS/cache"
# Grasp libraries made with the default options ship in models/grasps (docs/grasps.md): seed the
# cache with them. One made for other options or hand models is rebuilt and rewritten there.
for f in "$(dirname "$0")"/../models/grasps/*_grasps_v*.safetensors; do
  if [ -f "$f" ] && [ ! -f "$ASSETS/cache/$(basename "$f")" ]; then cp "$f" "$ASSETS/cache/"; fi
done
if [ -f "$ASSETS/.complete-3" ]; then
  echo "setup: assets present in $ASSETS"
  exit 0
fi
for entry in "${NPM_ASSETS[@]}"; do
  read -r spec sha file <<<"$entry"
  tgz="$ASSETS/npm/$file"
  if [ ! -f "$tgz" ] || ! echo "$sha  $tgz" | sha256sum -c --status; then
    echo "setup: npm pack $spec"
    (cd "$ASSETS/npm" && npm pack --silent "$spec" >/dev/null)
  fi
  if ! echo "$sha  $tgz" | sha256sum -c --status; then
    echo "setup: sha256 of $tgz does not match $sha; delete it and retry" >&2
    exit 1
  fi
done

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
tar -xzf "$ASSETS/npm/webxr-input-profiles-assets-1.0.20.tgz" -C "$tmp" \
  package/dist/profiles/generic-hand/left.glb package/dist/profiles/generic-hand/right.glb \
  package/LICENSE.md
cp "$tmp/package/dist/profiles/generic-hand/left.glb" "$tmp/package/dist/profiles/generic-hand/right.glb" "$ASSETS/hand/"
cp "$tmp/package/LICENSE.md" "$ASSETS/hand/LICENSE.md"
rm -rf "$tmp/package"

# bunny and teapot ship as CommonJS modules exporting positions/cells: convert them to JSON.
for name in bunny teapot; do
  mkdir -p "$tmp/$name"
  tar -xzf "$ASSETS/npm/$name-"*.tgz -C "$tmp/$name"
  main="$(node -e "console.log(require('$tmp/$name/package/package.json').main || 'index.js')")"
  node -e "
    const m = require('$tmp/$name/package/$main');
    const fs = require('fs');
    if (!m.positions || !m.cells) { console.error('$name: no positions/cells'); process.exit(1); }
    fs.writeFileSync('$ASSETS/objects/$name.json', JSON.stringify({positions: m.positions, cells: m.cells}));
  "
done
# three.js for `hoigpt serve`'s page: the module build and the loaders it uses, served from here.
mkdir -p "$ASSETS/three/addons/loaders" "$ASSETS/three/addons/controls" "$ASSETS/three/addons/utils"
tar -xzf "$ASSETS/npm/three-0.160.0.tgz" -C "$tmp" package/build/three.module.js package/LICENSE \
  package/examples/jsm/loaders/GLTFLoader.js package/examples/jsm/controls/OrbitControls.js \
  package/examples/jsm/utils/BufferGeometryUtils.js
cp "$tmp/package/build/three.module.js" "$tmp/package/LICENSE" "$ASSETS/three/"
cp "$tmp/package/examples/jsm/loaders/GLTFLoader.js" "$ASSETS/three/addons/loaders/"
cp "$tmp/package/examples/jsm/controls/OrbitControls.js" "$ASSETS/three/addons/controls/"
cp "$tmp/package/examples/jsm/utils/BufferGeometryUtils.js" "$ASSETS/three/addons/utils/"
rm -rf "$tmp/package"
# playwright-core (no dependencies of its own) drives Debian's chromium in the page's browser test.
rm -rf "$ASSETS/node/playwright-core"
mkdir -p "$ASSETS/node"
tar -xzf "$ASSETS/npm/playwright-core-1.64.1.tgz" -C "$tmp"
mv "$tmp/package" "$ASSETS/node/playwright-core"
touch "$ASSETS/.complete-3"
echo "setup: assets ready in $ASSETS"
