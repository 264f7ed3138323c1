# Sourced by scripts/demo and scripts/test (and by hand: `source scripts/env.sh`): a venv with
# the pinned ROS 2 wheels and this package (plain `pip install .`, so launch/ and config/ land
# in share/), and an environment that keeps DDS on loopback. It changes no shell option of
# the caller (no `set -e` left behind); a failing step returns 1.
_gyro_allan_env() {
  local root venv py stamp want
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
  venv="${GYRO_ALLAN_VENV:-$root/.venv}"
  py="${PYTHON:-python3}"
  if [ ! -x "$venv/bin/python" ]; then
    echo "creating $venv" >&2
    "$py" -m venv "$venv" || return 1
  fi
  stamp="$venv/.requirements.sha256"
  want="$(cat "$root"/requirements*.txt | sha256sum | cut -d' ' -f1)" || return 1
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/requirements-dev.txt" \
      || return 1
    echo "$want" > "$stamp"
  fi
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall "$root" \
    >/dev/null || return 1
  # the compiled loops (gyro_allan/core/_kernels.c) also into the source tree, which the tests
  # and the benches import; rebuilt only when the C file changed
  (cd "$root" && "$venv/bin/python" setup.py -q build_ext --inplace >/dev/null) || return 1
  ROOT="$root"
  VENV="$venv"
}
_gyro_allan_env || return 1
unset -f _gyro_allan_env
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d -t gyro_allan_roslog.XXXXXX)}"
export MPLBACKEND=Agg
