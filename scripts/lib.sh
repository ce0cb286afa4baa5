# Shared by scripts/run.sh and scripts/test.sh (sourced, not run): system packages and the project venvs.
#
# Both scripts install into a virtual environment of their own, made with the machine's python3 and
# without system site-packages, so only what pyproject.toml declares is importable (on Debian 12 the
# system pip refuses to install anyway: PEP 668). Debian packages are installed with apt when run as
# root; otherwise the apt-get line is printed and the script stops.

ERA_PYTHON="${ERA_PYTHON:-python3}"

# era_need_debs PKG... : install the Debian packages that are missing (root), or print the line and exit.
era_need_debs() {
  local missing=() pkg
  for pkg in "$@"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ]; then
    echo "missing Debian packages; run this once, then again:" >&2
    echo "  sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
  echo "installing Debian packages: ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
}

# era_python_debs: the packages python3 needs to make a venv (Debian splits ensurepip into python3-venv).
era_python_debs() {
  command -v "$ERA_PYTHON" >/dev/null 2>&1 || { echo "python3"; return; }
  "$ERA_PYTHON" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null || {
    echo "era-teleop needs Python >= 3.11; $ERA_PYTHON is $("$ERA_PYTHON" -V 2>&1)" >&2
    exit 1
  }
  "$ERA_PYTHON" -c 'import ensurepip, venv' 2>/dev/null || echo "python3-venv"
}

# era_venv DIR SPEC : make DIR (a venv without system site-packages) and install SPEC into it
# (e.g. '-e .[test]'). The venv is kept while pyproject.toml is unchanged, remade when it changes,
# and always made afresh when ERA_FRESH_VENV=1.
era_venv() {
  local dir="$1" spec="$2" stamp
  stamp="$(cat pyproject.toml "$0" scripts/lib.sh | sha256sum | cut -c1-16) $spec"
  if [ "${ERA_FRESH_VENV:-0}" = 1 ] || [ ! -x "$dir/bin/python" ] || [ "$(cat "$dir/.era-stamp" 2>/dev/null)" != "$stamp" ]; then
    echo "making $dir (python $("$ERA_PYTHON" -c 'import platform; print(platform.python_version())'), no system site-packages)"
    rm -rf "$dir"
    "$ERA_PYTHON" -m venv "$dir"
    # shellcheck disable=SC2086  # SPEC holds pip arguments
    "$dir/bin/python" -m pip install -q $spec
    echo "$stamp" >"$dir/.era-stamp"
  fi
}
