#!/usr/bin/env bash
# warp-lang for a GPU machine that has no network and takes at most 64 MiB of files a call.
# MuJoCo-MJX 3.17 ships MuJoCo Warp (impl='warp') but needs warp-lang==1.18.0, a 149 MB wheel
# whose CUDA library (warp/bin/warp.so, 298 MB, NVRTC linked in) is 78 MB even xz-compressed.
# So it travels in parts over calls to one warm machine (which keeps /tmp between calls):
#   here:            bash benchmarks/warp_parts.sh prepare        # -> .warp/a/ and .warp/b/
#   call 1 (carry .warp/a):         bash benchmarks/warp_parts.sh stash
#   call 2 (carry .warp/b and .whl): bash benchmarks/warp_parts.sh install && ... (PYTHONPATH=/tmp/site)
#           with .whl/ holding no pyopengl or glfw wheel (only rendering needs them): with them the
#           call is over 64 MiB. A warm machine keeps /tmp/site, so later calls need neither part.
# What is left out: the CPU kernel compiler (warp-clang.so; Warp then runs CUDA kernels only),
# Warp's examples and tests.
set -eu
mode=${1:?prepare, stash or install}
case "$mode" in
prepare)
  tmp=$(mktemp -d)
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 -d "$tmp" warp-lang==1.18.0
  (cd "$tmp" && unzip -q warp_lang-*.whl)
  rm -rf .warp && mkdir -p .warp/a .warp/b
  xz -T0 -9 -c "$tmp/warp/bin/warp.so" | split -b 56M - .warp/a/warp.so.xz.
  # the last part goes with the second call
  last=$(ls .warp/a/warp.so.xz.* | tail -1)
  mv "$last" .warp/b/
  tar -C "$tmp" -cJf .warp/b/warp-rest.tar.xz --exclude=warp/bin/warp.so --exclude=warp/bin/warp-clang.so \
    --exclude=warp/examples --exclude=warp/tests warp warp_lang-1.18.0.dist-info
  (cd "$tmp" && sha256sum warp/bin/warp.so | cut -d' ' -f1) > .warp/b/warp.so.sha256
  rm -rf "$tmp"
  du -sh .warp/a .warp/b
  ;;
stash)
  mkdir -p /tmp/warp-parts && cp .warp/a/* /tmp/warp-parts/ && ls -la /tmp/warp-parts
  ;;
install)
  mkdir -p /tmp/site
  tar -C /tmp/site -xJf .warp/b/warp-rest.tar.xz
  cp .warp/b/warp.so.xz.* /tmp/warp-parts/
  cat $(ls /tmp/warp-parts/warp.so.xz.* | sort) | xz -dc > /tmp/site/warp/bin/warp.so
  echo "$(cat .warp/b/warp.so.sha256)  /tmp/site/warp/bin/warp.so" | sha256sum -c -
  ;;
*)
  echo "unknown mode $mode"; exit 2
  ;;
esac
