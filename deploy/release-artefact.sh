#!/usr/bin/env bash
# Builds the release artefact for the Raspberry Pi 4 (64-bit Raspberry Pi OS):
#   dist/wristemg-<version>-aarch64-unknown-linux-gnu.tar.gz   the stripped binary (deploy
#       profile: LTO, one codegen unit), the systemd unit, its settings, the example
#       controller configuration, the udev rules and the README
#   dist/wristemg-<version>-aarch64-unknown-linux-gnu.tar.gz.sha256
# on an x86-64 Debian/Ubuntu machine, cross compiling. Run from anywhere:
#   bash deploy/release-artefact.sh
# It needs the aarch64 cross linker and the Rust target (`.ci/aarch64` installs both).
# Check on the Pi with `sha256sum -c wristemg-*.tar.gz.sha256`.
set -euo pipefail
cd "$(dirname "$0")/.."

TARGET=aarch64-unknown-linux-gnu
XDIR=target/aarch64
command -v aarch64-linux-gnu-gcc >/dev/null ||
  { echo "error: aarch64-linux-gnu-gcc missing (apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross)" >&2; exit 1; }
rustup target list --installed | grep -qx "$TARGET" || rustup target add "$TARGET"

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
cargo build --profile deploy --locked --target "$TARGET" --target-dir "$XDIR" -p wristemg

version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)
name="wristemg-$version-$TARGET"
bin="$XDIR/$TARGET/deploy/wristemg"
# The profile strips symbols already; strip again with the cross binutils in case the
# profile was overridden (CARGO_PROFILE_DEPLOY_STRIP), and check the result.
aarch64-linux-gnu-strip "$bin"
if aarch64-linux-gnu-readelf -S "$bin" | grep -qE '\.(symtab|debug_)'; then
  echo "error: $bin still has symbols or debug info" >&2
  exit 1
fi

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/$name"
cp "$bin" "$stage/$name/wristemg"
cp deploy/wristemg.service deploy/wristemg.default deploy/controller.toml \
  deploy/99-wristemg.rules README.md "$stage/$name/"
mkdir -p dist
# Fixed owner, order and times, so the same sources give the same archive.
tar --sort=name --owner=0 --group=0 --numeric-owner --mtime='2000-01-01 00:00Z' \
  -C "$stage" -cf - "$name" | gzip -n >"dist/$name.tar.gz"
(cd dist && sha256sum "$name.tar.gz" >"$name.tar.gz.sha256")
ls -l "dist/$name.tar.gz"
cat "dist/$name.tar.gz.sha256"
