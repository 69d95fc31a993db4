#!/usr/bin/env bash
# Install libmpg for C/C++ users: scripts/install_c.sh PREFIX (default /usr/local).
# Builds the release library, then installs the shared and static libraries (with the soname
# link), both headers, a pkg-config file and a CMake package config.
set -euo pipefail
cd "$(dirname "$0")/.."
PREFIX=${1:-/usr/local}
VERSION=$(cargo pkgid -p mpg-ffi | sed 's/.*[#@]//')
MAJOR=${VERSION%%.*}
cargo build --release -q -p mpg-ffi
install -d "$PREFIX/lib/pkgconfig" "$PREFIX/include" "$PREFIX/lib/cmake/mpg"
install -m 0755 target/release/libmpg.so "$PREFIX/lib/libmpg.so.$VERSION"
ln -sf "libmpg.so.$VERSION" "$PREFIX/lib/libmpg.so.$MAJOR"
ln -sf "libmpg.so.$MAJOR" "$PREFIX/lib/libmpg.so"
install -m 0644 target/release/libmpg.a "$PREFIX/lib/libmpg.a"
install -m 0644 include/mpg.h include/mpg.hpp "$PREFIX/include/"
cat > "$PREFIX/lib/pkgconfig/mpg.pc" <<PC
prefix=$PREFIX
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: mpg
Description: MPG: few-shot inverse RL environments, datasets and rewards (C ABI)
Version: $VERSION
Libs: -L\${libdir} -lmpg
Libs.private: -lpthread -ldl -lm
Cflags: -I\${includedir}
PC
cat > "$PREFIX/lib/cmake/mpg/mpgConfig.cmake" <<CM
# find_package(mpg) support: defines the imported target mpg::mpg.
add_library(mpg::mpg SHARED IMPORTED)
set_target_properties(mpg::mpg PROPERTIES
  IMPORTED_LOCATION "$PREFIX/lib/libmpg.so.$MAJOR"
  INTERFACE_INCLUDE_DIRECTORIES "$PREFIX/include")
set(mpg_VERSION "$VERSION")
CM
echo "installed libmpg $VERSION into $PREFIX"
