#!/usr/bin/env bash
# Cross-language clients against the real server binary.
#
# Usage: .ci/clients.sh PATH/TO/viswarp-server
#
# Installs what it needs (Debian packages with apt-get, a Python venv, npm ci), then:
# buf lint and buf breaking (against the newest proto/releases/v*.binpb), Python stubs
# (grpcio-tools), C# stubs (protoc + grpc_csharp_plugin), C++ stubs (protoc +
# grpc_cpp_plugin) compiled with g++ and linked into a smoke client; starts the server
# on 127.0.0.1:0 (address from its `listening on ADDR` line) and runs the Python, Node
# and C++ smoke clients and a buf curl call against it. The server is killed on exit.
# Scratch files (venv, generated code, objects) go to $VISWARP_CLIENTS_WORK, default
# target/clients. Prints the time of every step at the end.
set -euo pipefail

if [ $# -ne 1 ]; then
  echo "usage: $0 PATH/TO/viswarp-server" >&2
  exit 2
fi
[ -x "$1" ] || { echo "clients.sh: server binary '$1' not found or not executable" >&2; exit 2; }
SERVER_BIN=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
cd "$(dirname "$0")/.."
ROOT=$PWD
WORK=${VISWARP_CLIENTS_WORK:-$ROOT/target/clients}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
VENV=$WORK/venv
BUF=$ROOT/clients/node/node_modules/.bin/buf
PROTOS=(proto/viswarp/v1/*.proto)
APT_PACKAGES=(protobuf-compiler protobuf-compiler-grpc libprotobuf-dev libprotoc-dev libgrpc++-dev pkg-config g++ tar)
SUDO=
[ "$(id -u)" -eq 0 ] || SUDO=sudo

SERVER_PID=
ADDR=
STEPS=()
PASSED=0
CURRENT=

# Microseconds since the epoch.
now() { echo "${EPOCHREALTIME/./}"; }

summary() {
  local rc=$?
  if [ -n "$SERVER_PID" ]; then
    kill "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
  echo "== client step timings"
  for s in "${STEPS[@]}"; do echo "  $s"; done
  if [ $rc -ne 0 ]; then
    echo "FAILED step: ${CURRENT:-setup} (exit $rc)"
    if [ -s "$WORK/server.log" ]; then
      echo "-- server stderr (last 40 lines)"
      tail -n 40 "$WORK/server.log"
    fi
    echo "clients: $PASSED passed, 1 failed"
  else
    echo "clients: $PASSED passed, 0 failed"
  fi
  exit $rc
}
trap summary EXIT

# step NAME COMMAND...: runs COMMAND, records its wall time.
step() {
  local name=$1
  shift
  CURRENT=$name
  echo "== clients: $name"
  local t0
  t0=$(now)
  "$@"
  local us=$(($(now) - t0))
  STEPS+=("$(printf '%-20s %4d.%d s' "$name" $((us / 1000000)) $((us / 100000 % 10)))")
  PASSED=$((PASSED + 1))
  CURRENT=
}

install_debian_packages() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  if [ ${#missing[@]} -eq 0 ]; then
    echo "all Debian packages present"
    return
  fi
  echo "installing: ${missing[*]}"
  $SUDO apt-get update -q >/dev/null
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get -y -q install --no-install-recommends "${missing[@]}" >/dev/null
  protoc --version
}

python_env() {
  if [ ! -x "$VENV/bin/python" ]; then
    if ! python3 -m venv "$VENV" 2>/dev/null; then
      # Debian's python3 keeps ensurepip in a separate package.
      rm -rf "$VENV"
      $SUDO apt-get update -q >/dev/null
      $SUDO env DEBIAN_FRONTEND=noninteractive apt-get -y -q install --no-install-recommends python3-venv >/dev/null
      python3 -m venv "$VENV"
    fi
  fi
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r clients/python/requirements.txt
  "$VENV/bin/python" --version
}

node_env() {
  (cd clients/node && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error)
  node --version
  "$BUF" --version
}

buf_lint() {
  "$BUF" lint proto
  echo "buf lint: clean"
}

buf_breaking() {
  local against
  against=$(printf '%s\n' proto/releases/v*.binpb | sort -V | tail -n 1)
  "$BUF" breaking proto --against "$against"
  echo "buf breaking: no breaking change against $against"
}

python_stubs() {
  rm -rf "$WORK/python-gen"
  mkdir -p "$WORK/python-gen"
  "$VENV/bin/python" -m grpc_tools.protoc -I proto --python_out="$WORK/python-gen" \
    --pyi_out="$WORK/python-gen" --grpc_python_out="$WORK/python-gen" "${PROTOS[@]}"
  ls "$WORK/python-gen/viswarp/v1"
}

csharp_stubs() {
  local plugin out=$WORK/csharp-gen
  plugin=$(bash clients/csharp/build-plugin.sh "$WORK/csharp-plugin")
  rm -rf "$out"
  mkdir -p "$out"
  protoc -I proto --csharp_out="$out" --grpc_out="$out" --plugin=protoc-gen-grpc="$plugin" "${PROTOS[@]}"
  # No .NET SDK on Debian: check the generated clients instead of compiling them.
  for svc in Asset:Assets Scene:Scenes Perception:Perception Warp:Warp; do
    local file=$out/${svc#*:}Grpc.cs cls=${svc%%:*}ServiceClient
    grep -q "namespace Viswarp.V1" "$file" || { echo "$file: no namespace Viswarp.V1" >&2; return 1; }
    grep -q "partial class $cls " "$file" || { echo "$file: no class $cls" >&2; return 1; }
  done
  grep -q 'AsyncDuplexStreamingCall<global::Viswarp.V1.WarpSessionRequest, global::Viswarp.V1.WarpSessionResponse> WarpSession' \
    "$out/WarpGrpc.cs" || { echo "WarpGrpc.cs: no duplex WarpSession" >&2; return 1; }
  ls "$out"
}

cpp_build() {
  local out=$WORK/cpp-gen obj=$WORK/cpp-obj
  rm -rf "$out" "$obj"
  mkdir -p "$out" "$obj"
  protoc -I proto --cpp_out="$out" --grpc_out="$out" --plugin=protoc-gen-grpc=/usr/bin/grpc_cpp_plugin "${PROTOS[@]}"
  local cflags libs
  cflags="-std=c++17 -O0 -I$out $(pkg-config --cflags grpc++ protobuf)"
  libs=$(pkg-config --libs grpc++ protobuf)
  # shellcheck disable=SC2016 # expanded by the inner shell
  printf '%s\n' "$out"/viswarp/v1/*.cc "$ROOT/clients/cpp/smoke.cc" |
    CFLAGS=$cflags OBJ=$obj xargs -P "$(nproc)" -I{} sh -c 'g++ $CFLAGS -c "$1" -o "$OBJ/$(basename "$1" .cc).o"' _ {}
  # shellcheck disable=SC2086 # word lists
  g++ -o "$WORK/cpp-smoke" "$obj"/*.o $libs
  local objs=("$obj"/*.o)
  echo "compiled ${#objs[@]} objects, linked $WORK/cpp-smoke"
}

start_server() {
  rm -f "$WORK/server.out" "$WORK/server.log"
  "$SERVER_BIN" --listen 127.0.0.1:0 --log warn >"$WORK/server.out" 2>"$WORK/server.log" </dev/null &
  SERVER_PID=$!
  local _
  for _ in $(seq 600); do
    ADDR=$(sed -n 's/^listening on //p' "$WORK/server.out" | head -n 1)
    [ -n "$ADDR" ] && break
    kill -0 "$SERVER_PID" 2>/dev/null || { echo "server exited before listening" >&2; return 1; }
    sleep 0.1
  done
  [ -n "$ADDR" ] || { echo "server printed no 'listening on' line within 60 s" >&2; return 1; }
  echo "server pid $SERVER_PID listening on $ADDR"
}

python_client() {
  PYTHONPATH="$WORK/python-gen" "$VENV/bin/python" clients/python/smoke.py --addr "$ADDR"
}

node_client() {
  node clients/node/smoke.js --addr "$ADDR"
}

cpp_client() {
  "$WORK/cpp-smoke" "$ADDR"
}

buf_curl() {
  "$BUF" curl --protocol grpc --http2-prior-knowledge -d '{}' \
    "http://$ADDR/viswarp.v1.SceneService/ListBuiltins" >"$WORK/list-builtins.json"
  "$VENV/bin/python" - "$WORK/list-builtins.json" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
ids = [s["scene"]["id"] for s in r.get("scenes", [])]
if "pillar" not in ids:
    sys.exit(f"buf curl ListBuiltins (via reflection): no 'pillar' among scenes {ids}")
print(f"buf curl ListBuiltins (schema via reflection): {len(ids)} scenes {', '.join(ids)}; {len(r.get('assets', []))} assets")
EOF
}

step "debian packages" install_debian_packages
step "python venv + pip" python_env
step "npm ci" node_env
step "buf lint" buf_lint
step "buf breaking" buf_breaking
step "python stubs" python_stubs
step "c# stubs" csharp_stubs
step "c++ stubs + g++" cpp_build
step "start server" start_server
step "python client" python_client
step "node client" node_client
step "c++ client" cpp_client
step "buf curl" buf_curl
