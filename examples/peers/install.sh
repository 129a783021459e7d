#!/usr/bin/env bash
# Installs the peer SPH codes that `peers.py --same-size` runs, into a scratch directory:
#   bash examples/peers/install.sh DIR
# PySPH 1.0b2 (builds from source: numpy, cython, mako, pytools, beaker, compyle, cyarray first
# (and matplotlib, which the dam-break example imports after its run), then
# `pip install --no-build-isolation pysph==1.0b2`, about 6 minutes on 2 cores), SPlisHSPlasH 2.19
# (`pip install pysplishsplash==2.19.0`) and salva2d 0.11 (crates.io, `salva_main.rs`).
set -eu
P=${1:?usage: install.sh DIR}
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$P"
python3 -m venv "$P/venv"
"$P/venv/bin/pip" install -U pip setuptools wheel
"$P/venv/bin/pip" install numpy cython mako pytools beaker compyle cyarray h5py matplotlib
"$P/venv/bin/pip" install --no-build-isolation pysph==1.0b2
python3 -m venv "$P/venv_sps"
"$P/venv_sps/bin/pip" install pysplishsplash==2.19.0
mkdir -p "$P/salva/src"
cp "$HERE/salva_main.rs" "$P/salva/src/main.rs"
cp "$HERE/salva_Cargo.toml" "$P/salva/Cargo.toml"
(cd "$P/salva" && cargo build --release)
