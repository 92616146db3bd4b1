#!/usr/bin/env bash
# CI for the Python package: lints the PyO3 crate, builds the abi3 wheel (debug profile, so
# that it reuses what `cargo test` compiled) in a fresh virtual environment under the system
# temporary folder, installs it there and runs the pytest suite (round trips with Open3D and
# trimesh, a torus reconstruction's error). Run from anywhere: `bash python/ci.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
cargo clippy -p octosurf-python --all-targets --locked -- -D warnings
# Open3D's wheel links libusb, which Debian does not install by default.
if ! ldconfig -p | grep -q 'libusb-1.0\.so\.0'; then
    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
fi
scratch="$(mktemp -d "${TMPDIR:-/tmp}/octosurf-python-ci.XXXXXX")"
trap 'rm -rf "$scratch"' EXIT
python3 -m venv "$scratch/venv"
py="$scratch/venv/bin/python"
"$py" -m pip install -q "maturin>=1.9,<2" numpy pytest trimesh open3d
"$scratch/venv/bin/maturin" build --profile dev --locked -m python/Cargo.toml -o "$scratch/wheels"
"$py" -m pip install -q "$scratch"/wheels/octosurf-*.whl
# From outside the checkout, so that `import octosurf` is the installed wheel.
cd "$scratch"
"$py" -c 'import octosurf; print("octosurf", octosurf.__version__, "from", octosurf.__file__)'
"$py" -m pytest -q -p no:cacheprovider "$root/python/tests"
