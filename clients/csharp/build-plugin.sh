#!/usr/bin/env bash
# Prints the path of a grpc_csharp_plugin for protoc, building it when needed.
#
# Usage: clients/csharp/build-plugin.sh WORK_DIR
#
# Debian ships grpc_cpp_plugin (and the python/ruby/php ones) in
# protobuf-compiler-grpc, but not grpc_csharp_plugin. When /usr/bin/grpc_csharp_plugin
# is absent this downloads Debian's source package of the installed
# protobuf-compiler-grpc (same gRPC version) with apt-get, using private apt lists
# under WORK_DIR so the system's apt configuration is untouched, and compiles the two
# C# generator files against libprotoc-dev. The result is cached in WORK_DIR.
# Needs: apt-get, tar, g++, pkg-config, libprotoc-dev, libgrpc++-dev, protobuf-compiler-grpc.
# Progress goes to stderr; stdout is only the plugin's path.
set -euo pipefail

if [ -x /usr/bin/grpc_csharp_plugin ]; then
  echo /usr/bin/grpc_csharp_plugin
  exit 0
fi
work=${1:?usage: build-plugin.sh WORK_DIR}
mkdir -p "$work"
work=$(cd "$work" && pwd)
src_version=$(dpkg-query -W -f='${source:Version}' protobuf-compiler-grpc)
plugin=$work/grpc_csharp_plugin
if [ -x "$plugin" ] && [ "$(cat "$plugin.version" 2>/dev/null)" = "$src_version" ]; then
  echo "$plugin"
  exit 0
fi

# deb-src entries mirroring the system's own deb entries (same archive, same keys).
apt_dir=$work/apt
rm -rf "$apt_dir"
mkdir -p "$apt_dir/lists/partial" "$apt_dir/cache/archives/partial" "$apt_dir/src"
if [ -f /etc/apt/sources.list.d/debian.sources ]; then
  list=$apt_dir/src.sources
  sed -e 's/^Types:.*/Types: deb-src/' /etc/apt/sources.list.d/debian.sources >"$list"
elif grep -q '^deb ' /etc/apt/sources.list 2>/dev/null; then
  list=$apt_dir/src.list
  sed -n 's/^deb /deb-src /p' /etc/apt/sources.list >"$list"
else
  echo "build-plugin.sh: no Debian apt sources found to derive deb-src entries from" >&2
  exit 1
fi
apt_opts=(
  -o "Dir::Etc::SourceList=$list" -o Dir::Etc::SourceParts=/nonexistent
  -o "Dir::State::Lists=$apt_dir/lists" -o "Dir::Cache=$apt_dir/cache"
  -o APT::Sandbox::User=root -qq
)
echo "build-plugin.sh: fetching Debian source grpc=$src_version" >&2
apt-get "${apt_opts[@]}" update >/dev/null
(cd "$apt_dir/src" && apt-get "${apt_opts[@]}" source --download-only "grpc=$src_version" >/dev/null)
tar -xzf "$apt_dir"/src/grpc_*.orig.tar.gz -C "$apt_dir/src" --strip-components=1 --wildcards '*/src/compiler/*'
# shellcheck disable=SC2046 # pkg-config output is a word list
g++ -std=c++17 -O1 -I"$apt_dir/src" -o "$plugin.tmp" \
  "$apt_dir/src/src/compiler/csharp_generator.cc" "$apt_dir/src/src/compiler/csharp_plugin.cc" \
  $(pkg-config --cflags protobuf) -lprotoc $(pkg-config --libs protobuf)
mv "$plugin.tmp" "$plugin"
echo "$src_version" >"$plugin.version"
rm -rf "$apt_dir"
echo "$plugin"
