#!/usr/bin/env bash
# Renders a fixed set of commands (one process, sort-first units on every backend and balancer,
# caches and occlusion culling, a store, sort-last, shadows, animations) with the binary $1
# into the directory $2 and prints "sha256 name" per image. Run it with the binaries before
# and after a refactoring and diff the outputs: every image must stay byte-identical.
#   scripts/image-hashes.sh target/release/sortfirst /tmp/images-after > after.txt
set -u
BIN=$(realpath "$1"); OUT=$2; rm -rf "$OUT"; mkdir -p "$OUT"; cd "$OUT"
$BIN generate shepp-logan --dims 96,96,80 -o sl.nrrd >/dev/null
$BIN generate cloud --dims 64,64,64 --type f32 -o cl.nii.gz >/dev/null
$BIN generate marschner-lobb --dims 48,48,48 --type u16 -o ml.mhd >/dev/null
$BIN convert sl.nrrd -o sl.zarr >/dev/null 2>&1
r() { name=$1; shift; if $BIN "$@" >/dev/null 2>"$name.err"; then :; else echo "FAIL $name: $(tail -1 $name.err)"; fi; }
S="--size 160x120"
r single       render sl.nrrd --tf ct-bone $S -o single.png
r shade        render sl.nrrd --tf ct-bone --shade $S -o shade.png
r bg           render cl.nii.gz --tf cloud --background 0.2,0.3,0.4 $S -o bg.png
r ertoff       render ml.mhd --tf grey-ramp --ert 1 --culling off $S -o ertoff.png
r units4       render sl.nrrd --tf ct-bone --units 4 $S -o units4.png
r units5seq    render sl.nrrd --tf ct-skin --units 5 --cluster sequential --balance performance $S -o units5seq.png
r static3      render cl.nii.gz --tf cloud --units 3 --balance static --show-partition $S -o static3.png
r occl         render sl.nrrd --tf ct-bone --units 4 --occlusion-culling on --unit-memory 200KiB --cache lru $S -o occl.png
r store        render sl.zarr --tf ct-bone --units 2 $S -o store.png
r storeone     render sl.zarr --tf ct-bone $S -o storeone.png
r sl_ds        render sl.nrrd --tf ct-bone --units 4 --distribution sort-last $S -o sl_ds.png
r sl_bs        render sl.nrrd --tf ct-bone --units 3 --distribution sort-last --composite binary-swap --rle $S -o sl_bs.png
r sl_store     render sl.zarr --tf ct-bone --units 2 --distribution sort-last $S -o sl_store.png
r shadow1      render sl.nrrd --tf ct-bone --shadows $S -o shadow1.png
r shadow3      render sl.nrrd --tf ct-bone --shadows --units 3 --light point:300,-200,150 $S -o shadow3.png
r anim         animate sl.nrrd --tf ct-bone --orbit 20,3 --units 2 --size 96x64 -o anim
r animsl       animate ml.mhd --tf grey-ramp --explore 3 --units 2 --distribution sort-last --size 96x64 -o animsl
r animsh       animate sl.nrrd --tf ct-bone --orbit 30,2 --shadows --size 96x64 -o animsh
find . -name '*.png' | sort | xargs sha256sum
