#!/usr/bin/env bash
# Builds Sagitta's .deb with cargo-deb (metadata: [package.metadata.deb] in Cargo.toml),
# installs it with dpkg and checks that the installed program starts (`sagitta --version`).
# Installs cargo-deb first when it is missing. Run from anywhere; uses sudo when not root.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! cargo deb --version >/dev/null 2>&1; then
  echo "installing cargo-deb (cargo install cargo-deb --locked)" >&2
  cargo install cargo-deb --locked
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

start=$(date +%s)
# Release build of the binary (GUI included), stripped, packed with the desktop entry and icons.
cargo deb --locked --strip
target_dir=$(cargo metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')
deb=$(ls -t "$target_dir"/debian/sagitta_*.deb | head -n 1)
echo "built $deb ($(du -h "$deb" | cut -f1)) in $(( $(date +%s) - start )) s" >&2

$SUDO dpkg -i "$deb"
installed=$(command -v sagitta)
version=$("$installed" --version)
echo "$installed --version: $version"
expected="sagitta $(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n 1)"
if [ "$version" != "$expected" ]; then
  echo "expected \"$expected\"" >&2
  exit 1
fi
for f in /usr/share/applications/sagitta.desktop /usr/share/icons/hicolor/256x256/apps/sagitta.png \
         /usr/share/icons/hicolor/scalable/apps/sagitta.svg; do
  [ -f "$f" ] || { echo "missing after install: $f" >&2; exit 1; }
done
if command -v desktop-file-validate >/dev/null; then
  desktop-file-validate /usr/share/applications/sagitta.desktop
fi
echo "ok: installed and started in $(( $(date +%s) - start )) s" >&2
