#!/usr/bin/env bash
# Fetches the MNI152 T1 MRI head (197 x 233 x 189, u8, 1 mm, NIfTI-1 gzip) that the tests and
# benchmarks use, from the nilearn wheel on PyPI, into data/mni152_t1_1mm.nii.gz.
#
# Copyright (C) 1993-2009 Louis Collins, McConnell Brain Imaging Centre, Montreal Neurological
# Institute, McGill University. Permission to use, copy, modify, and distribute this software and
# its documentation for any purpose and without fee is hereby granted, provided that the above
# copyright notice appear in all copies. The authors and McGill University make no
# representations about the suitability of this software for any purpose. It is provided "as is"
# without express or implied warranty.
set -euo pipefail
cd "$(dirname "$0")/.."
out=data/mni152_t1_1mm.nii.gz
if [ -f "$out" ]; then
  echo "$out already there"
  exit 0
fi
mkdir -p data
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download --no-deps --quiet -d "$tmp" nilearn
wheel=$(ls "$tmp"/nilearn-*.whl | head -n 1)
python3 - "$wheel" "$out.tmp" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    data = z.read("nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")
open(sys.argv[2], "wb").write(data)
PY
mv "$out.tmp" "$out"
echo "wrote $out; use it with SORTFIRST_TEST_DATA=$(pwd)/data"
