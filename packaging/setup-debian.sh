#!/usr/bin/env bash
# Installs the Debian packages Sagitta needs to build, run and test:
# the FFmpeg libraries and their headers (video input), clang for bindgen, the ffmpeg
# command-line tool (the tests encode videos with it), and the X11/EGL/xkbcommon libraries
# the window opens with, and zenity for the file dialogs where there is no desktop portal.
# Safe to run again. Uses sudo when not run as root.
set -euo pipefail

packages=(
  pkg-config clang libclang-dev
  libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libswresample-dev
  libavfilter-dev libavdevice-dev
  ffmpeg
  libx11-dev libxkbcommon-x11-0 libgl1 libegl1 libfontconfig1-dev
  zenity
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup-debian: all packages present"
  exit 0
fi

sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
echo "setup-debian: installing ${missing[*]}"
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
