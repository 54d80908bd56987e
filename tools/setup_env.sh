#!/usr/bin/env bash
# Create or refresh the project's environment in .venv (idempotent; fast when nothing changed).
#   1. the virtual environment and the pinned dependencies of requirements.lock;
#   2. the repair of the ROS wheels' hard-coded build paths (docs/environment.md, pitfall 1);
#   3. ctr_msgs built by rosidl and installed into the venv prefix (imports with nothing set);
#   4. the Python packages built with colcon --symlink-install into the venv prefix: node executables at
#      .venv/lib/<package>/<executable> and the ament index markers, exactly where `ros2 run` looks, and the
#      compiled 1 kHz ticks (pybind11 extensions, built in place beside their Python modules);
#   5. Debian's chromium for the console's browser test (apt, when missing and root);
#   6. .venv/bin/activate extended with the ROS environment (AMENT_PREFIX_PATH, LOCALHOST discovery).
# Every step is skipped when the hash of its inputs is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY_PACKAGES="ctr_common ctr_kinematics ctr_vision ctr_force ctr_control ctr_sim ctr_console"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

say() { printf '[setup] %s\n' "$*"; }
hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -c1-16; }
stamp_ok() { [ -f "$VENV/.stamp-$1" ] && [ "$(cat "$VENV/.stamp-$1")" = "$2" ]; }
stamp_set() { echo "$2" > "$VENV/.stamp-$1"; }

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x "$VENV/bin/python" ]; then
  say "creating $VENV with $($PYTHON --version)"
  "$PYTHON" -m venv "$VENV"
fi
# The wheels' bootstrap re-executes Python with its own LD_LIBRARY_PATH; start clean of any other env's.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
VPY="$VENV/bin/python"

# 1. dependencies
h=$(hash_of requirements.lock)
if ! stamp_ok deps "$h"; then
  # uv (pinned in the lock) installs the lock several times faster than pip on a cold cache (both with bytecode
  # compiled); pip stays the fallback when uv cannot be had.
  uv_pin=$(grep -E '^uv==' requirements.lock || true)
  if [ -n "$uv_pin" ] && "$VPY" -m pip install --quiet --disable-pip-version-check "$uv_pin"; then
    say "installing pinned dependencies with uv (requirements.lock, about 20 s on a fresh machine)"
    [ -z "${SSL_CERT_FILE:-}" ] && [ -f /etc/ssl/certs/ca-certificates.crt ] && export SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt
    "$VENV/bin/uv" pip install --quiet --python "$VPY" --native-tls --compile-bytecode -r requirements.lock
  else
    say "installing pinned dependencies with pip (requirements.lock, about a minute on a fresh machine)"
    "$VPY" -m pip install --quiet --disable-pip-version-check -r requirements.lock
  fi
  rm -f "$VENV"/.stamp-msgs "$VENV"/.stamp-pkgs
  stamp_set deps "$h"
fi

# 2. the wheels' exported CMake files name the interpreter of the machine that built them
PYINC=$("$VPY" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
NPINC=$("$VPY" -c "import numpy; print(numpy.get_include())")
if [ ! -f "$PYINC/Python.h" ]; then
  echo "[setup] error: Python.h not found in $PYINC; rosidl needs the Python headers (apt-get install python3.11-dev)" >&2
  exit 1
fi
bad=$(grep -rl "/opt/python/cp311-cp311" "$VENV"/share/*/cmake/ 2>/dev/null || true)
if [ -n "$bad" ]; then
  say "repairing hard-coded build paths in $(echo "$bad" | wc -l) CMake files"
  echo "$bad" | xargs sed -i \
    -e "s#/opt/python/cp311-cp311/include/python3.11#$PYINC#g" \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NPINC#g"
fi

export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
mkdir -p "$ROOT/build"
COLCON=(colcon --log-base "$ROOT/build/log" build --merge-install --install-base "$VENV" --build-base "$ROOT/build")
[ -s "$VENV/.colcon_install_layout" ] || echo merged > "$VENV/.colcon_install_layout"
[ -s "$ROOT/build/.built_by" ] || echo colcon > "$ROOT/build/.built_by"

# 3. interfaces
h=$(hash_of ctr_msgs/CMakeLists.txt ctr_msgs/package.xml ctr_msgs/msg/* ctr_msgs/srv/* requirements.lock)
if ! stamp_ok msgs "$h"; then
  say "building ctr_msgs (rosidl, about 30 s)"
  "${COLCON[@]}" --base-paths "$ROOT/ctr_msgs" --event-handlers console_cohesion- summary- \
     --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VPY" > "$ROOT/build/ctr_msgs.log" 2>&1 \
     || { tail -40 "$ROOT/build/ctr_msgs.log" >&2; exit 1; }
  stamp_set msgs "$h"
  rm -f "$VENV"/.stamp-pkgs
fi

# 4. Python packages (symlinked: source edits are live; only setup.py / package.xml / new files need this step)
#    and the compiled 1 kHz ticks (C++17 pybind11 extensions from <package>/src and ctr_common/include), which
#    compile against the wheels' rcl and the messages' C code, ctr_msgs' included: after step 3.
files=(ctr_common/ctr_common/rt_build.py ctr_common/include/ctr_common/*.hpp)
for p in $PY_PACKAGES; do
  files+=("$p/setup.py" "$p/setup.cfg" "$p/package.xml")
  [ -d "$p/src" ] && files+=("$p"/src/*)
done
# the installed data files too (setup.py's data_files globs): a new or removed config / launch file is installed
listed=(); for p in $PY_PACKAGES; do for d in config resource launch; do [ -d "$p/$d" ] && listed+=("$p/$d"); done; done
h_pkgs=$( (hash_of "${files[@]}"; ls "${listed[@]}") | sha256sum | cut -c1-16)
# every package's compiled sources (<package>/src/<name>.cpp -> <package>/<package>/_<name>.*.so)
sources=(); for p in $PY_PACKAGES; do for src in "$p"/src/*.cpp; do [ -e "$src" ] && sources+=("$src"); done; done
missing=0   # a compiled module removed by hand (make clean of the tree, a checkout) is built again
for src in "${sources[@]}"; do
  pkg=${src%%/*}; mod=$(basename "$src" .cpp)
  ls "$pkg/$pkg/_$mod".*.so >/dev/null 2>&1 || missing=1
done
if ! stamp_ok pkgs "$h_pkgs" || [ "$missing" = 1 ]; then
  say "building the Python packages and the compiled 1 kHz ticks with colcon (symlink install, about a minute)"
  # setuptools rebuilds an extension only when its .cpp is newer than the module, not when a header changed
  for src in "${sources[@]}"; do
    pkg=${src%%/*}; rm -f "$pkg/$pkg/_$(basename "$src" .cpp)".*.so; rm -rf "build/$pkg/build"
  done
  paths=(); for p in $PY_PACKAGES; do paths+=("$ROOT/$p"); done
  colcon --log-base "$ROOT/build/log-python" build --merge-install --install-base "$VENV" --build-base "$ROOT/build" \
     --symlink-install --base-paths "${paths[@]}" --event-handlers console_cohesion- summary- \
     > "$ROOT/build/python_packages.log" 2>&1 || { tail -60 "$ROOT/build/python_packages.log" >&2; exit 1; }
  # colcon's develop install puts build/<pkg> on PYTHONPATH through its setup scripts; a .pth does the same
  # for every Python of the venv, so `. .venv/bin/activate` (or no activation at all) is enough.
  site=$("$VPY" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
  : > "$site/ctr_stent_develop.pth"
  for p in $PY_PACKAGES; do echo "$ROOT/build/$p" >> "$site/ctr_stent_develop.pth"; done
  stamp_set pkgs "$h_pkgs"
fi

# 5. the browser of the console's browser test (tests/test_console_browser.py): Debian's chromium, installed with apt
#    when it is missing and this is root (a few seconds to check when it is there; playwright comes from the lock
#    and drives this browser, it never downloads one)
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing Debian's chromium for the console's browser test (apt-get, a minute or two)"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } > "$ROOT/build/chromium_apt.log" 2>&1 \
      || say "warning: apt-get could not install chromium (build/chromium_apt.log); the console's browser test will fail"
  else
    say "note: no chromium; the console's browser test needs it (as root: apt-get install chromium)"
  fi
fi

# 6. activation: the ROS environment of docs/environment.md
if ! grep -q "ctr-stent environment" "$VENV/bin/activate"; then
  cat >> "$VENV/bin/activate" <<'ACT'

# --- ctr-stent environment (added by tools/setup_env.sh) ---
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Nothing leaves the loopback interface unless you opt in (README "Network: loopback only, unless you opt in").
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_VERSION=2 ROS_PYTHON_VERSION=3 ROS_DISTRO=jazzy
ACT
fi
cat > "$VENV/bin/ctr-run" <<'RUN'
#!/usr/bin/env bash
# ctr-run <package> <executable> [args...]: what `ros2 run` does, for this environment (no ros2cli here).
exec "$(dirname "$0")/python" -m ctr_common.launch run "$@"
RUN
chmod +x "$VENV/bin/ctr-run"
say "environment ready: . .venv/bin/activate"
